"""The pilot specs of ``benchmarks.pilots_cfd`` (``--escape``, ``--map-planner``, ``--map-filter``) and the
planning fields a map planner names, each parsed with an error message that says what was expected."""

from __future__ import annotations

from typing import Any

import numpy as np

from benchmarks.flight import FlightCase, cfd_field, escape_settings


def parse_escape(spec: str) -> tuple[str, tuple[tuple[str, float], ...]]:
    """``"NAME"`` or ``"NAME=key:value,key:value"`` (``--escape``) -> (name, overrides); raises ValueError."""
    name, sep, rest = spec.partition("=")
    pairs: list[tuple[str, float]] = []
    for item in [q for q in rest.split(",") if q.strip()] if sep else []:
        k, colon, v = item.partition(":")
        if not colon:
            raise ValueError(f"--escape {spec!r}: expected key:value, got {item!r}")
        try:
            pairs.append((k.strip(), float(v)))
        except ValueError:
            raise ValueError(f"--escape {spec!r}: the value of {k.strip()!r} must be a number, got {v!r}") from None
    if sep and not pairs:
        raise ValueError(f"--escape {spec!r}: no settings after '='")
    escape_settings(dict(pairs))     # unknown keys fail here, before any flight
    return name, tuple(pairs)


def escape_spec(name: str, overrides: tuple[tuple[str, tuple[tuple[str, float], ...]], ...]) -> str:
    """The ``--escape`` spec that :func:`parse_escape` reads back: NAME or NAME=key:value,..."""
    over = dict(overrides).get(name, ())
    return name + ("=" + ",".join(f"{k}:{v:g}" for k, v in over) if over else "")


def parse_map_filter(spec: str) -> tuple[str, int]:
    """``"NAME"`` or ``"NAME=K"`` (``--map-filter``) -> (name, K >= 1; default 4): the pilot's safety filter also
    respects the K nearest building footprints of the map (``ShieldConfig.map_keep``); raises ValueError."""
    name, sep, k = spec.partition("=")
    try:
        keep = int(k) if sep else 4
    except ValueError:
        raise ValueError(f"--map-filter {spec!r}: expected NAME or NAME=K with K a whole number") from None
    if not name or keep < 1:
        raise ValueError(f"--map-filter {spec!r}: expected NAME or NAME=K with K >= 1")
    return name, keep


PLAN_FIELDS = ("surrogate", "analytic", "uniform", "still", "truth")   # the map planner's planning fields ("truth":
                                                                        # the flown OpenFOAM field, a reference)


def parse_map_planner(spec: str) -> tuple[str, str, bool]:
    """``"surrogate"`` / ``"still:plan"`` / ``"surrogate:plan:filter"`` -> (planning field, local wind, through
    the safety filter); raises ValueError."""
    parts = spec.split(":")
    src, local = parts[0], (parts[1] if len(parts) > 1 else "drift")
    filt = len(parts) > 2 and parts[2] == "filter"
    if src not in PLAN_FIELDS or local not in ("drift", "plan") or len(parts) > 3 or (len(parts) == 3 and not filt):
        raise ValueError(f"--map-planner {spec!r}: expected FIELD[:LOCAL][:filter] with FIELD one of "
                         f"{', '.join(PLAN_FIELDS)} and LOCAL drift or plan")
    return src, local, filt


def parse_forecast_error(text: str) -> tuple[float, float]:
    """``"10,15"`` (``--forecast-error DEG,PCT``) -> (10.0, 15.0): the weather report's inlet is off by DEG degrees
    of direction and PCT percent of speed; raises ValueError naming the flag."""
    from sim_server.forecast import parse_forecast_error as parse

    try:
        return parse(text)
    except ValueError as e:
        raise ValueError(f"--forecast-error: {e}") from None


def forecast_winds(cases: list[FlightCase], error: tuple[float, float], seed: int) -> list[Any]:
    """The inlet wind of each case's weather report (``protocol.layout.WindCondition``): the flown inlet with its
    direction off by +-``error[0]`` deg and its speed by +-``error[1]`` %, the signs drawn per case from ``seed``
    (the same report for every pilot that reads it); the exact inlet for (0, 0)."""
    from protocol.layout import WindCondition
    from sim_server.forecast import report_inlet  # the one rule, also the simulator's forecast observation's

    deg, pct = error
    if deg == 0.0 and pct == 0.0:
        return [WindCondition(fc.angle_deg, fc.speed_ms) for fc in cases]
    rng = np.random.default_rng(seed)
    signs = rng.choice([-1.0, 1.0], size=(len(cases), 2))
    return [report_inlet(WindCondition(fc.angle_deg, fc.speed_ms), s, deg, pct) for fc, s in zip(cases, signs)]


def plan_fields(src: str, cases: list[FlightCase], items: list[tuple[FlightCase, Any]],
                surrogate_checkpoint: str, forecast_error: tuple[float, float] = (0.0, 0.0),
                seed: int = 0) -> list[Any]:
    """The map-informed planner's planning field per case (m/s): the wind server's surrogate, the analytic model
    (wind_server/baselines/analytic.py), the inlet wind everywhere ("uniform": all a drone measures at take-off)
    or still air; "truth" is the flown OpenFOAM field itself (with local wind "plan": privileged, a reference).
    The forecasts (surrogate, analytic, uniform) read the weather report's inlet (:func:`forecast_winds`, with
    ``forecast_error``); still air and the truth know no inlet."""
    from protocol.schemas import WindField

    if src == "truth":
        return [cfd_field(fc, c) for fc, c in items]
    if src == "still":
        return [WindField(np.zeros_like(c.ux), np.zeros_like(c.uy), c.layout.district_size_m / c.ux.shape[0])
                for _, c in items]
    winds = forecast_winds(cases, forecast_error, seed)
    if src == "analytic":
        from wind_server.baselines.analytic import analytic_field
        return [analytic_field(fc.layout, w) for fc, w in zip(cases, winds)]
    if src == "uniform":
        from wind_server.baselines.uniform import uniform_field
        return [uniform_field(fc.layout, w) for fc, w in zip(cases, winds)]
    from wind_server.surrogate.inference import Surrogate

    model = Surrogate.load(surrogate_checkpoint, threads=1, precision="fp32")
    return [model.predict([fc.layout], [w])[0] for fc, w in zip(cases, winds)]
