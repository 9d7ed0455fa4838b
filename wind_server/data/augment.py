"""The D4 symmetries of a case (re-exported from ``protocol.symmetry``, where the simulator uses them too)."""

from protocol.symmetry import (N_SYMMETRIES, canonical_symmetry, inverse_symmetry, transform_angle, transform_layout,
                               transform_scalar, transform_vector, transform_wind)

__all__ = ["N_SYMMETRIES", "canonical_symmetry", "inverse_symmetry", "transform_angle", "transform_layout",
           "transform_scalar", "transform_vector", "transform_wind"]
