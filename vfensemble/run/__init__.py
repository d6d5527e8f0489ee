"""Running the model: `simulate` (an ensemble in chunks under a memory budget), the
per-channel `summary` of a simulation, and the kernel's speed against scipy
(`bench`) and against the C yardsticks (`yardstick`).
"""
