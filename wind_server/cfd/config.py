"""The one configuration of the OpenFOAM ground-truth generator (the recipe: wind_server/cfd/README.md).

Every number here is part of the data set's definition: changing the margin, the grid or the averaging window
changes the fields by more than the statistical noise (the pipeline: wind_server/cfd/README.md). ``steps_scale``
shortens the run (steady chunk and cap, URANS spin-up and averaging) for tests only; data sets use 1.0.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from protocol.bounds import check_fields, setting
from protocol.layout import DEFAULT_GRID_N, DISTRICT_SIZE_M

FIDELITIES = ("urans", "steady")


@dataclass(frozen=True)
class CfdConfig:
    """Settings of one 2D OpenFOAM case (SI units: m, s, m/s, m^2/s).

    Attributes:
        n: district cells per side (dx = district_size_m / n; one cell thick, dz = dx).
        district_size_m: side of the square district, m.
        margin_factor: margin width on every side in units of district_size_m (the data set uses 1.0).
        max_ratio: largest growth ratio of consecutive margin cells (the margin cell count is the smallest
            that keeps the solved ratio at or below this).
        speed_ms: inlet speed U_in, m/s.
        nu_m2s: kinematic viscosity, m^2/s.
        turbulence_intensity: inlet I (k = 1.5 (I U)^2).
        mixing_length_m: inlet mixing length l (epsilon = Cmu^0.75 k^1.5 / l), m.
        cmu: k-epsilon C_mu.
        side_threshold: |d.n| below which a side is slip (d wind direction, n outward normal).
        steady_chunk_iters: simpleFoam iterations per convergence check.
        steady_max_iters: simpleFoam iteration cap.
        steady_tol: stop when the district velocity changes by less than this relative L2 per chunk.
        spinup_flowthroughs: URANS spin-up before averaging, in flow-through times L/U_in.
        average_flowthroughs: URANS averaging window, in L/U_in.
        max_co: largest Courant number of the adaptive time step.
        n_correctors: PISO pressure correctors per time step.
        steps_scale: factor on all iteration counts and simulated times (1.0 for data; < 1 for quick tests).
        write_precision: significant digits of written fields and cell centres (>= 10 for exact mapping).
        tool_timeout_s: wall-clock limit of a single OpenFOAM tool run, s.
        fidelity: "urans" (the ground truth: steady start, then the URANS time-mean) or "steady" (the cheap
            low-fidelity label: stage 1 alone, the steady first-order simpleFoam field, ~1/7 of the cost).
    """

    n: int = setting(DEFAULT_GRID_N, ge=4, help="district cells per side")
    district_size_m: float = DISTRICT_SIZE_M
    margin_factor: float = 1.0
    max_ratio: float = 1.08
    speed_ms: float = setting(5.0, gt=0, help="inlet speed m/s")
    nu_m2s: float = 1.5e-5
    turbulence_intensity: float = 0.10
    mixing_length_m: float = 10.0
    cmu: float = 0.09
    side_threshold: float = 0.02
    steady_chunk_iters: int = 100
    steady_max_iters: int = setting(1000, ge=1, help="simpleFoam iteration cap (the URANS recipe: 1000; the steady "
                                                     "label set: 500)")
    steady_tol: float = 2e-3
    spinup_flowthroughs: float = 2.0
    average_flowthroughs: float = 4.0
    max_co: float = 1.0
    n_correctors: int = 2
    steps_scale: float = setting(1.0, gt=0, le=10, help="factor on iteration counts and simulated times (1.0 for "
                                                        "data; < 1 only for tests)")
    write_precision: int = 10
    tool_timeout_s: float = 3600.0
    fidelity: str = setting("urans", choices=FIDELITIES, help="urans: the ground truth; steady: stage 1 alone, "
                                                               "the cheap low-fidelity label")

    def __post_init__(self) -> None:
        if self.n < 4:
            raise ValueError(f"CfdConfig.n: need at least 4 cells per side, got {self.n}")
        if not 0.0 < self.steps_scale <= 10.0:
            raise ValueError(f"CfdConfig.steps_scale: must be in (0, 10], got {self.steps_scale}")
        if self.speed_ms <= 0:
            raise ValueError(f"CfdConfig.speed_ms: must be > 0 m/s, got {self.speed_ms}")
        if self.fidelity not in FIDELITIES:
            raise ValueError(f"CfdConfig.fidelity: one of {FIDELITIES}, got {self.fidelity!r}")
        if self.write_precision < 10:
            raise ValueError("CfdConfig.write_precision: needs >= 10 digits for the exact cell-centre mapping")
        check_fields(self)

    @property
    def dx_m(self) -> float:
        return self.district_size_m / self.n

    @property
    def flowthrough_s(self) -> float:
        """One flow-through time L / U_in in seconds."""
        return self.district_size_m / self.speed_ms

    @property
    def chunk_iters(self) -> int:
        return max(5, int(round(self.steady_chunk_iters * self.steps_scale)))

    @property
    def max_iters(self) -> int:
        return max(self.chunk_iters, int(round(self.steady_max_iters * self.steps_scale / self.chunk_iters))
                   * self.chunk_iters)

    @property
    def write_interval_s(self) -> float:
        """URANS write interval: one (scaled) flow-through time; every stage time is a multiple of it."""
        return self.flowthrough_s * self.steps_scale

    @property
    def spinup_s(self) -> float:
        return self.spinup_flowthroughs * self.write_interval_s

    @property
    def average_s(self) -> float:
        return self.average_flowthroughs * self.write_interval_s

    def inlet_turbulence(self) -> dict[str, float]:
        """Inlet k (m^2/s^2), epsilon (m^2/s^3) and omega (1/s) from I and l."""
        k = 1.5 * (self.turbulence_intensity * self.speed_ms) ** 2
        eps = self.cmu ** 0.75 * k ** 1.5 / self.mixing_length_m
        return {"k_in": k, "eps_in": eps, "omega_in": eps / (self.cmu * k)}

    def to_json_dict(self) -> dict[str, Any]:
        return asdict(self)
