"""The model as data: parameter sets and their reading (`params`), ensembles of them
(`ensemble`), and two independent implementations that check the kernels: the
plain-numpy body-cover equations (`reference`) and the one-mass model (`one_mass`).
"""
