"""Boundary conditions from the wind direction: per-side inlet / outlet / slip and the initial 0/ fields.

d = (cos theta, sin theta) is the direction the wind blows towards (CCW from east), n each side's outward normal:
inlet where d.n < -threshold, outlet where d.n > threshold, slip otherwise (README of the shared data set).
"""

from __future__ import annotations

import math

from .config import CfdConfig
from .dicts import foam_header

SIDE_NORMALS: dict[str, tuple[float, float]] = {
    "west": (-1.0, 0.0), "east": (1.0, 0.0), "south": (0.0, -1.0), "north": (0.0, 1.0)}


def classify_sides(angle_deg: float, threshold: float = 0.02) -> dict[str, str]:
    """``{"west"|"east"|"south"|"north": "inlet"|"outlet"|"slip"}`` for a wind blowing towards ``angle_deg``."""
    a = math.radians(angle_deg)
    d = (math.cos(a), math.sin(a))
    out = {}
    for side, (nx, ny) in SIDE_NORMALS.items():
        dn = d[0] * nx + d[1] * ny
        out[side] = "inlet" if dn < -threshold else ("outlet" if dn > threshold else "slip")
    return out


def _vec(v: tuple[float, float]) -> str:
    return f"({v[0]!r} {v[1]!r} 0)"


def initial_fields(cfg: CfdConfig, angle_deg: float) -> dict[str, str]:
    """Text of 0/U, 0/p, 0/k, 0/epsilon, 0/nut (internal field: the inlet state; p = 0)."""
    sides = classify_sides(angle_deg, cfg.side_threshold)
    a = math.radians(angle_deg)
    u_in = (cfg.speed_ms * math.cos(a), cfg.speed_ms * math.sin(a))
    turb = cfg.inlet_turbulence()
    k_in, eps_in = turb["k_in"], turb["eps_in"]

    def field(cls: str, name: str, dims: str, internal: str, per_kind: dict[str, str], wall: str) -> str:
        body = [foam_header(cls, name, "0"), f"dimensions      {dims};\n\ninternalField   uniform {internal};\n\n",
                "boundaryField\n{\n"]
        for side, kind in sides.items():
            body.append(f"    {side}\n    {{\n{per_kind[kind]}    }}\n")
        body.append(f"    buildings\n    {{\n{wall}    }}\n")
        body.append("    frontAndBack\n    {\n        type            empty;\n    }\n}\n")
        return "".join(body)

    zg = "        type            zeroGradient;\n"
    u = _vec(u_in)
    fields = {
        "U": field("volVectorField", "U", "[0 1 -1 0 0 0 0]", u, {
            "inlet": f"        type            fixedValue;\n        value           uniform {u};\n",
            "outlet": (f"        type            inletOutlet;\n        inletValue      uniform {u};\n"
                       f"        value           uniform {u};\n"),
            "slip": "        type            slip;\n"},
            "        type            noSlip;\n"),
        "p": field("volScalarField", "p", "[0 2 -2 0 0 0 0]", "0", {
            "inlet": zg, "outlet": "        type            fixedValue;\n        value           uniform 0;\n",
            "slip": zg}, zg),
    }
    for name, val, dims, wall_type in (("k", k_in, "[0 2 -2 0 0 0 0]", "kqRWallFunction"),
                                       ("epsilon", eps_in, "[0 2 -3 0 0 0 0]", "epsilonWallFunction")):
        fields[name] = field("volScalarField", name, dims, repr(val), {
            "inlet": f"        type            fixedValue;\n        value           uniform {val!r};\n",
            "outlet": (f"        type            inletOutlet;\n        inletValue      uniform {val!r};\n"
                       f"        value           uniform {val!r};\n"),
            "slip": zg},
            f"        type            {wall_type};\n        value           uniform {val!r};\n")
    calc = "        type            calculated;\n        value           uniform 0;\n"
    fields["nut"] = field("volScalarField", "nut", "[0 2 -1 0 0 0 0]", "0",
                          {"inlet": calc, "outlet": calc, "slip": calc},
                          "        type            nutkWallFunction;\n        value           uniform 0;\n")
    return fields
