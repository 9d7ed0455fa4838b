"""Baselines of the wind surrogate (the paper's Table 1): uniform free stream, analytic wakes, superposition."""
