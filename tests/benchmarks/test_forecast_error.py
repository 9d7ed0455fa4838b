"""The weather report's inlet error of ``benchmarks.pilots_cfd --forecast-error``: hand-computed winds, the exact
inlet at 0/0, one report per case for every pilot (seeded), and bad specs refused naming the flag."""

from __future__ import annotations

import pytest

from benchmarks.flight import FlightCase
from benchmarks.pilot_specs import forecast_winds, parse_forecast_error
from protocol.layout import random_layout


def _cases() -> list[FlightCase]:
    lay = random_layout(1)
    return [FlightCase(f"c{k}", f"c{k}", lay, a, 10.0) for k, a in enumerate((355.0, 20.0, 180.0, 90.0))]


def test_each_report_is_off_by_the_error_in_both_quantities() -> None:
    cases = _cases()
    for fc, w in zip(cases, forecast_winds(cases, (10.0, 15.0), seed=3)):
        d = (w.angle_deg - fc.angle_deg + 180.0) % 360.0 - 180.0
        assert abs(abs(d) - 10.0) < 1e-9 and 0.0 <= w.angle_deg < 360.0
        assert min(abs(w.speed_ms - 8.5), abs(w.speed_ms - 11.5)) < 1e-9        # 10 m/s -+ 15 %


def test_the_same_seed_gives_every_pilot_the_same_report_and_zero_is_exact() -> None:
    cases = _cases()
    assert forecast_winds(cases, (20.0, 25.0), 7) == forecast_winds(cases, (20.0, 25.0), 7)
    exact = forecast_winds(cases, (0.0, 0.0), 7)
    assert [(w.angle_deg, w.speed_ms) for w in exact] == [(fc.angle_deg, fc.speed_ms) for fc in cases]


@pytest.mark.parametrize("bad", ["10", "a,b", "10,100", "-5,10", "200,5", "1,2,3"])
def test_bad_specs_name_the_flag(bad: str) -> None:
    with pytest.raises(ValueError, match="--forecast-error"):
        parse_forecast_error(bad)
    assert parse_forecast_error("10,15") == (10.0, 15.0)
