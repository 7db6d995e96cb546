"""One table says what each engine setting is (app.config.SETTING_INFO, beside SETTING_RANGES):
the Settings page, the API's range errors and docs/configuration.md must agree with it."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

from app.config import SETTING_INFO, SETTING_RANGES, setting_number, setting_range_problem
from app.engine.core import EngineConfig

DOC = Path(__file__).resolve().parents[1] / "docs" / "configuration.md"
HEADER = "| key | setting | unit | default | range (inclusive) | what it does |\n|---|---|---|---|---|---|\n"


def expected_table() -> str:
    defaults = EngineConfig()
    rows = []
    for key, info in SETTING_INFO.items():
        if key not in SETTING_RANGES:
            continue
        low, high = SETTING_RANGES[key]
        rows.append(
            f"| `{key}` | {info.label} | {info.unit or '–'} | "
            f"{setting_number(getattr(defaults, key))} | "
            f"{setting_number(low)} – {setting_number(high)} | {info.help} |\n"
        )
    return HEADER + "".join(rows)


def test_every_engine_setting_has_words_and_every_number_a_range() -> None:
    defaults = EngineConfig()
    names = [f.name for f in fields(EngineConfig)]
    assert set(SETTING_INFO) == set(names)
    for name in names:
        info = SETTING_INFO[name]
        assert info.label and info.help and "_" not in info.label, name
        assert len(info.help) <= 120 and "\n" not in info.help, name  # one line
        value = getattr(defaults, name)
        if isinstance(value, int | float) and not isinstance(value, bool):
            low, high = SETTING_RANGES[name]
            assert low <= value <= high, name


def test_the_configuration_doc_lists_each_setting_as_the_table_says() -> None:
    text = DOC.read_text(encoding="utf-8")
    table = expected_table()
    assert table in text, f"docs/configuration.md must carry this table:\n{table}"


def test_a_refused_value_is_named_in_words_with_its_unit() -> None:
    assert setting_range_problem("max_sog_kn", 60.0) == (
        "max_sog_kn 60.0: must be between 0.01 and 50 kn (top speed counted as parked)"
    )
    assert setting_range_problem("window_tolerance_deg", 0) == (
        "window_tolerance_deg 0: must be between 0.01 and 10° (window tolerance)"
    )
    assert setting_range_problem("max_protection_deg", 11.0) is not None  # newly bounded
    assert setting_range_problem("hold_s", 60.0) is None
