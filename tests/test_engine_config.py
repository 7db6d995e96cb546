"""EngineConfig: the published defaults, validation naming the field, mapping from TOML."""

from __future__ import annotations

import dataclasses

import pytest

from app.engine import ALARMS, DECISIONS, GATES, STEPS, EngineConfig, gate_text


def test_published_defaults() -> None:
    c = EngineConfig()
    assert (c.window_samples, c.window_tolerance_deg) == (10, 0.3)
    assert (c.results_required, c.result_tolerance_deg) == (3, 0.3)
    assert (c.fix_max_age_s, c.max_sog_kn, c.max_drift_m) == (5.0, 1.0, 30.0)
    assert (c.max_compass_spread_deg, c.settle_s) == (2.0, 10.0)
    assert (c.max_elevation_error_deg, c.max_correction_deg) == (1.0, 25.0)
    assert c.follow_threshold_deg == 0.5


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("window_samples", 1),
        ("window_samples", 2.5),
        ("results_required", 0),
        ("window_tolerance_deg", 0.0),
        ("window_tolerance_deg", float("nan")),
        ("max_sog_kn", -1.0),
        ("settle_s", -0.1),
        ("max_correction_deg", 181.0),
        ("fix_max_age_s", "5"),
        ("wmm_date", "Dec 2026"),
        ("follow_threshold_deg", True),
    ],
)
def test_invalid_values_raise_naming_the_field(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=field):
        EngineConfig(**{field: value})  # type: ignore[arg-type]


def test_settle_may_be_zero() -> None:
    assert EngineConfig(settle_s=0.0).settle_s == 0.0


def test_from_mapping() -> None:
    c = EngineConfig.from_mapping({"window_samples": 12, "max_sog_kn": 2, "wmm_date": "2026-01-02"})
    assert c.window_samples == 12 and c.max_sog_kn == 2.0 and isinstance(c.max_sog_kn, float)
    with pytest.raises(ValueError, match="'window_size'"):
        EngineConfig.from_mapping({"window_size": 12})
    assert EngineConfig.from_mapping(EngineConfig().as_dict()) == EngineConfig()
    import datetime
    import tomllib

    table = tomllib.loads("[engine]\nwmm_date = 2026-12-01\n")["engine"]
    assert isinstance(table["wmm_date"], datetime.date)
    assert EngineConfig.from_mapping(table).wmm_date == "2026-12-01"


def test_config_is_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        EngineConfig().settle_s = 3.0  # type: ignore[misc]


def test_every_gate_has_a_plain_language_reason_with_the_configured_values() -> None:
    c = EngineConfig(fix_max_age_s=7.0)
    assert "7 s" in gate_text("fix_stale", c)
    for key in GATES:
        assert "{" not in gate_text(key, c)
    assert [s for s, _ in STEPS][-1] == "measuring"
    for row in DECISIONS:  # the decision table's alarms are alarms with words
        assert row.alarm is None or row.alarm in ALARMS
