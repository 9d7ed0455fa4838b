"""``OPENFOAM``: the marks of a test module that runs OpenFOAM (``pytestmark = OPENFOAM``): marked ``openfoam`` and
skipped, saying how to install it, where the tools are missing."""

from __future__ import annotations

import pytest

from wind_server.cfd.runner import OpenFoamMissingError, check_openfoam

try:
    check_openfoam()
    HAVE_FOAM = True
except OpenFoamMissingError:
    HAVE_FOAM = False

OPENFOAM = [pytest.mark.openfoam,
            pytest.mark.skipif(not HAVE_FOAM, reason="OpenFOAM not installed (apt-get install -y openfoam)")]
