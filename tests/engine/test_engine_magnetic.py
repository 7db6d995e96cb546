"""The World Magnetic Model wrapper and the variation choice."""

from __future__ import annotations

import pytest

from app.engine.magnetic import MagneticModel, VariationSelector, date_of_unix, parse_date

SOKCHO = (38.2, 128.6)  # the Korean east coast


def test_wmm_declination_on_the_korean_east_coast_december_2026() -> None:
    m = MagneticModel()
    d = m.declination(*SOKCHO, 0.0, (2026, 12, 15))
    assert d is not None
    assert d.value_deg == pytest.approx(-9.34, abs=0.005)
    # NOAA's WMM2025 error model: sqrt(0.26² + (5417 nT / H)²), H ≈ 29,400 nT here
    assert d.horizontal_nt == pytest.approx(29_411, rel=0.002)
    assert d.uncertainty_deg == pytest.approx(0.319, abs=0.002)


def test_wmm_is_cached_by_rounded_position_and_date() -> None:
    m = MagneticModel()
    a = m.declination(38.2, 128.6, 20.0, (2026, 12, 1))
    b = m.declination(38.2001, 128.6002, 25.0, (2026, 12, 1))  # same 0.01° cell, same 100 m
    assert a == b and m.computations == 1
    m.declination(38.3, 128.6, 20.0, (2026, 12, 1))
    m.declination(38.2, 128.6, 20.0, (2027, 12, 1))
    assert m.computations == 3


def test_wmm_outside_its_validity_gives_none() -> None:
    assert MagneticModel().declination(*SOKCHO, 0.0, (2031, 1, 1)) is None


def test_date_from_unix_time_only_when_it_is_unix_time() -> None:
    assert date_of_unix(1_796_083_200.0) == (2026, 12, 1)
    assert date_of_unix(1_796_083_199.0) == (2026, 11, 30)
    assert date_of_unix(1234.5) is None  # a log with another time origin
    assert parse_date("2026-12-01") == (2026, 12, 1)


def test_variation_choice_is_held_while_a_window_is_open() -> None:
    sel = VariationSelector(MagneticModel(), hold_s=300.0)

    def pos() -> tuple[float, float, float]:
        return (*SOKCHO, 0.0)

    def date() -> tuple[int, int, int]:
        return (2026, 12, 1)

    v = sel.select(0.0, None, False, pos, date)
    assert v is not None and v.source == "wmm"
    # the compass's field appears mid-window: not taken until the window closes
    v = sel.select(1.0, -8.5, True, pos, date)
    assert v is not None and v.source == "wmm"
    v = sel.select(2.0, None, False, pos, date)
    assert v is not None and (v.source, v.value_deg) == ("sentence", -8.5)
    # the field disappears (variation lifetime): its last value is held
    v = sel.select(200.0, None, False, pos, date)
    assert v is not None and (v.source, v.value_deg) == ("sentence", -8.5)
    # RMC's variation is next in line once the sentence's is older than the hold
    sel.seen_rmc(310.0, -9.3)
    v = sel.select(400.0, None, False, pos, date)
    assert v is not None and (v.source, v.value_deg) == ("rmc", -9.3)
    assert sel.select(800.0, None, False, lambda: None, lambda: None) is None
