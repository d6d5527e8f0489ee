"""The asymmetry plane: the factors (Q_lr, Q_ap) of a parameter set (`asymmetry`) and
the classifier over the plane (`classify`).
"""
