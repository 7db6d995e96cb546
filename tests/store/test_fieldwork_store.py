"""The store's field-work section on a real SQLite file: migration 0002, surveys and their
readings, verifications and their entries, the open → finished rule, validation, the audit."""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from app.store import Store, StoreError, load_migrations

STATES = ["compass only", "radar power on", "radiating"]


@pytest.fixture
def store(tmp_path: Path) -> Iterator[Store]:
    s = Store(tmp_path / "fw.db", busy_timeout_s=0.5)
    yield s
    s.close()


def reading_kw(**over: Any) -> dict[str, Any]:
    kw: dict[str, Any] = {
        "state": "compass only", "started_at": 1.0, "ended_at": 2.0, "samples": 1,
        "mean_deg": 1.0, "std_deg": 0.0, "max_dev_deg": 0.0, "by": "op",
    }  # fmt: skip
    kw.update(over)
    return kw


def entry_kw(**over: Any) -> dict[str, Any]:
    kw: dict[str, Any] = {
        "t": 1000.0, "relative_deg": 58.0, "heading_deg": 41.4, "heading_raw_deg": 43.3,
        "average_s": 1.0, "samples": 10, "correction_deg": -1.9, "correction_id": 4, "mode": "A",
        "uncertainty_deg": 0.25, "true_deg": 99.4, "known_az_deg": 100.0, "error_deg": -0.6,
        "compass_error_deg": 1.3, "by": "op",
    }  # fmt: skip
    kw.update(over)
    return kw


def test_migration_adds_the_tables(tmp_path: Path) -> None:
    db = tmp_path / "m.db"
    with Store(db) as s:
        assert s.schema_version() == len(load_migrations()) >= 2
    names = {
        r[0]
        for r in sqlite3.connect(db).execute("SELECT name FROM sqlite_master WHERE type='table'")
    }
    assert {"surveys", "survey_readings", "verifications", "verification_entries"} <= names
    with Store(db) as s:  # reopening applies nothing twice
        assert s.schema_version() == len(load_migrations())


def test_survey_lifecycle(store: Store) -> None:
    s = store.add_survey(
        position="ceiling centre", states=STATES, duration_s=60.0, threshold_deg=1.0, by="op"
    )
    assert s.status == "open" and s.states == STATES and s.created_by == "op"
    r1 = store.add_survey_reading(
        s.id, state="compass only", started_at=10.0, ended_at=70.0, samples=600, mean_deg=42.1,
        std_deg=0.3, max_dev_deg=0.9, by="op",
    )  # fmt: skip
    r2 = store.add_survey_reading(
        s.id, state="radiating", started_at=80.0, ended_at=140.0, samples=0, mean_deg=None,
        std_deg=None, max_dev_deg=None, by="op",
    )  # fmt: skip
    assert [r.id for r in store.list_survey_readings(s.id)] == [r1.id, r2.id]
    assert r2.mean_deg is None and r2.samples == 0
    with pytest.raises(StoreError) as e:
        store.add_survey_reading(s.id, **reading_kw(state="not a state"))
    assert e.value.kind == "invalid"
    done = store.finish_survey(s.id, by="sup")
    assert done.status == "finished" and done.finished_by == "sup"
    with pytest.raises(StoreError) as e:
        store.add_survey_reading(s.id, **reading_kw())
    assert e.value.kind == "conflict"
    with pytest.raises(StoreError) as e:
        store.finish_survey(s.id, by="sup")
    assert e.value.kind == "conflict"
    with pytest.raises(StoreError) as e:
        store.finish_survey(9999, by="sup")
    assert e.value.kind == "not_found"
    assert store.get_survey(9999) is None
    assert [a.what for a in store.list_audit(what="survey.")][::-1] == [
        "survey.add", "survey.reading", "survey.reading", "survey.finish",
    ]  # fmt: skip


def test_survey_listing_newest_first(store: Store) -> None:
    ids = [
        store.add_survey(
            position=f"p{i}", states=STATES, duration_s=5.0, threshold_deg=1.0, by="op"
        ).id
        for i in range(3)
    ]
    assert [s.id for s in store.list_surveys()] == ids[::-1]
    assert [s.id for s in store.list_surveys(limit=1, offset=1)] == [ids[1]]
    store.finish_survey(ids[0], by="op")
    assert store.count_surveys() == 3 and store.count_surveys(status="open") == 2
    assert [s.id for s in store.list_surveys(status="finished")] == [ids[0]]


@pytest.mark.parametrize(
    "over",
    [
        {"position": " "},
        {"states": ["only one"]},
        {"states": ["a", "A"]},
        {"states": ["a", ""]},
        {"duration_s": 0.0},
        {"duration_s": float("nan")},
        {"threshold_deg": -1.0},
    ],
)
def test_survey_validation(store: Store, over: dict[str, Any]) -> None:
    kw: dict[str, Any] = {"position": "x", "states": STATES, "duration_s": 5.0,
                          "threshold_deg": 1.0, "by": "op"} | over  # fmt: skip
    with pytest.raises(StoreError) as e:
        store.add_survey(**kw)
    assert e.value.kind == "invalid"
    assert store.count_surveys() == 0


def test_verification_lifecycle_and_exclusion(store: Store) -> None:
    v = store.add_verification(target="lighthouse", azimuth_deg=100.0, by="op")
    assert v.azimuth_deg == 100.0 and v.target_lat is None
    p = store.add_verification(target="buoy", target_lat=37.9, target_lon=128.8, by="op")
    assert p.azimuth_deg is None and (p.target_lat, p.target_lon) == (37.9, 128.8)
    e1 = store.add_verification_entry(v.id, **entry_kw())
    e2 = store.add_verification_entry(v.id, **entry_kw(relative_deg=178.0, mode="E"))
    assert (e1.samples, e1.average_s, e1.mode) == (10, 1.0, "A") and not e1.excluded
    out = store.set_verification_entry_excluded(e2.id, True, by="op", reason="typo")
    assert out.excluded and out.excluded_reason == "typo"
    back = store.set_verification_entry_excluded(e2.id, False, by="op")
    assert not back.excluded and back.excluded_reason is None
    assert [e.id for e in store.list_verification_entries(v.id)] == [e1.id, e2.id]
    assert store.list_verification_entries(p.id) == []
    store.finish_verification(v.id, by="op")
    for call in (
        lambda: store.add_verification_entry(v.id, **entry_kw()),
        lambda: store.set_verification_entry_excluded(e1.id, True, by="op"),
        lambda: store.finish_verification(v.id, by="op"),
    ):
        with pytest.raises(StoreError) as e:
            call()
        assert e.value.kind == "conflict"
    with pytest.raises(StoreError) as e:
        store.set_verification_entry_excluded(99999, True, by="op")
    assert e.value.kind == "not_found"
    assert store.count_verifications() == 2
    assert [x.id for x in store.list_verifications()] == [p.id, v.id]
    whats = [a.what for a in store.list_audit(what="verification.")][::-1]
    assert whats[:4] == ["verification.add", "verification.add", "verification.entry",
                         "verification.entry"]  # fmt: skip
    assert "verification.exclude" in whats and whats[-1] == "verification.finish"


@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"azimuth_deg": 10.0, "target_lat": 1.0, "target_lon": 2.0},
        {"target_lat": 1.0},
        {"azimuth_deg": 360.0},
        {"azimuth_deg": float("inf")},
        {"target_lat": 91.0, "target_lon": 0.0},
    ],
)
def test_verification_target_validation(store: Store, kw: dict[str, Any]) -> None:
    with pytest.raises(StoreError) as e:
        store.add_verification(target="t", by="op", **kw)
    assert e.value.kind == "invalid"


@pytest.mark.parametrize(
    "over", [{"mode": "V"}, {"samples": 0}, {"heading_deg": float("nan")}, {"correction_id": "x"}]
)
def test_entry_validation(store: Store, over: dict[str, Any]) -> None:
    v = store.add_verification(target="t", azimuth_deg=1.0, by="op")
    with pytest.raises(StoreError) as e:
        store.add_verification_entry(v.id, **entry_kw(**over))
    assert e.value.kind == "invalid"
    assert store.list_verification_entries(v.id) == []


def test_entry_for_unknown_verification(store: Store) -> None:
    with pytest.raises(StoreError) as e:
        store.add_verification_entry(42, **entry_kw())
    assert e.value.kind == "not_found"
