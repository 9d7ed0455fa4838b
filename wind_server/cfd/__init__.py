"""OpenFOAM v1912 ground truth for the wind surrogate (the recipe: wind_server/cfd/README.md).

``python -m wind_server.cfd generate|reproduce|check``; the pipeline of one case is
:func:`wind_server.cfd.case.run_case`, the settings :class:`wind_server.cfd.config.CfdConfig`.
"""

from .config import CfdConfig
from .runner import CfdError, OpenFoamMissingError, check_openfoam

__all__ = ["CfdConfig", "CfdError", "OpenFoamMissingError", "check_openfoam"]
