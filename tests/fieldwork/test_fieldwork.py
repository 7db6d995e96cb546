"""Field work's pure parts (app/fieldwork.py): circular statistics, the heading history and its
circular interpolation (across 359°/0°), the survey table and recommendation, verification
entries and their summary, the target azimuth, the CSV cells."""

from __future__ import annotations

import math

import pytest
from geographiclib.geodesic import Geodesic

from app.fieldwork import (
    PUBLISHED_MAX_ERROR_DEG,
    HeadingRing,
    HeadingSample,
    OutOfHistory,
    _csv_cell,
    bearing_answer,
    circular_stats,
    distinct_headings,
    entry_values,
    interpolate_deg,
    survey_report,
    target_azimuth,
    verification_summary,
)
from app.store.rows import Survey, SurveyReading, VerificationEntry

T0 = 1_800_000_000.0


def sample(
    t: float, heading: float | None, raw: float | None = None, **kw: object
) -> HeadingSample:
    return HeadingSample(
        t,
        heading,
        raw if raw is not None else heading,
        kw.get("correction_deg", 1.5),  # type: ignore[arg-type]
        str(kw.get("mode", "A" if heading is not None else "V")),
        kw.get("uncertainty_deg", 0.2),  # type: ignore[arg-type]
        kw.get("correction_id", 7),  # type: ignore[arg-type]
    )


def ring_of(*pairs: tuple[float, float | None]) -> HeadingRing:
    r = HeadingRing()
    for dt, h in pairs:
        r.add(sample(T0 + dt, h))
    return r


# --------------------------------------------------------------------------------------------
# circular statistics


def test_circular_stats_across_north() -> None:
    mean, std, max_dev = circular_stats([359.0, 1.0, 359.5, 0.5])
    assert mean is not None and std is not None and max_dev is not None
    assert abs(((mean + 180) % 360) - 180) < 1e-9  # 0°, not 180°
    assert max_dev == pytest.approx(1.0)
    # circular standard deviation of ±1, ±0.5: close to the linear one (0.79°) for small spreads
    assert std == pytest.approx(math.sqrt((1 + 1 + 0.25 + 0.25) / 4), rel=1e-3)


def test_circular_stats_empty_and_cancelling() -> None:
    assert circular_stats([]) == (None, None, None)
    assert circular_stats([0.0, 180.0]) == (None, None, None)


@pytest.mark.parametrize(
    ("a", "b", "frac", "want"),
    [
        (359.8, 0.2, 0.5, 0.0),
        (359.0, 1.0, 0.25, 359.5),
        (10.0, 350.0, 0.5, 0.0),
        (90.0, 100.0, 0.3, 93.0),
    ],
)
def test_interpolation_takes_the_shorter_arc(a: float, b: float, frac: float, want: float) -> None:
    got = interpolate_deg(a, b, frac)
    assert abs(((got - want + 180) % 360) - 180) < 1e-9
    assert 0.0 <= got < 360.0


# --------------------------------------------------------------------------------------------
# the heading history


def test_ring_interpolates_across_359_0() -> None:
    r = ring_of((0.0, 359.8), (0.1, 0.2))
    got = r.at(T0 + 0.05, now=T0 + 0.2, gap_s=2.0)
    assert got.source == "interpolated"
    assert got.sample.heading_deg is not None
    assert abs(((got.sample.heading_deg + 180) % 360) - 180) < 1e-5  # 0.0, never 180
    three_quarters = r.at(T0 + 0.075, now=T0 + 0.2, gap_s=2.0).sample.heading_deg
    assert three_quarters == pytest.approx(0.1, abs=1e-5)


def test_ring_snaps_to_a_sample_within_a_millisecond() -> None:
    r = ring_of((0.0, 10.0), (0.1, 12.0))
    # an ISO time is truncated to the millisecond: 0.0996 s is the 0.1 s sample, not 99.6 %
    got = r.at(T0 + 0.0996, now=T0 + 0.2, gap_s=2.0)
    assert got.source == "sample" and got.sample.heading_deg == 12.0
    assert r.at(T0 + 0.1004, now=T0 + 0.2, gap_s=2.0).sample.heading_deg == 12.0


def test_ring_holds_the_newest_until_the_compass_timeout() -> None:
    r = ring_of((0.0, 10.0), (0.1, 12.0))
    held = r.at(T0 + 1.0, now=T0 + 1.0, gap_s=2.0)
    assert held.source == "held" and held.sample.heading_deg == 12.0
    silent = r.at(T0 + 3.0, now=T0 + 3.0, gap_s=2.0)
    assert silent.source == "none" and silent.sample.heading_deg is None
    assert silent.sample.mode == "V"


def test_ring_does_not_interpolate_across_a_gap_or_an_invalid_sample() -> None:
    r = ring_of((0.0, 10.0), (5.0, 20.0))
    assert r.at(T0 + 2.5, now=T0 + 6, gap_s=2.0).source == "none"
    r2 = ring_of((0.0, 10.0), (0.1, None))
    near_valid = r2.at(T0 + 0.02, now=T0 + 1, gap_s=2.0)
    assert near_valid.source == "held" and near_valid.sample.heading_deg == 10.0
    assert r2.at(T0 + 0.08, now=T0 + 1, gap_s=2.0).source == "none"


def test_ring_refuses_times_outside_it() -> None:
    r = ring_of((0.0, 10.0), (0.1, 12.0))
    with pytest.raises(OutOfHistory, match="older than the heading history"):
        r.at(T0 - 1.0, now=T0 + 0.2, gap_s=2.0)
    with pytest.raises(OutOfHistory, match="in the future"):
        r.at(T0 + 5.0, now=T0 + 0.2, gap_s=2.0)
    with pytest.raises(OutOfHistory, match="no heading"):
        HeadingRing().at(T0, now=T0, gap_s=2.0)
    with pytest.raises(OutOfHistory):
        r.at(math.nan, now=T0, gap_s=2.0)


def test_ring_keeps_only_its_span_and_ignores_time_running_backwards() -> None:
    r = HeadingRing(span_s=60.0)
    for i in range(0, 1000):  # 100 s at 10 Hz
        r.add(sample(T0 + i * 0.1, float(i % 360)))
    assert r.newest_t == pytest.approx(T0 + 99.9)
    assert r.oldest_t is not None and r.oldest_t >= T0 + 99.9 - 60.0 - 1e-6
    assert len(r) == pytest.approx(601, abs=1)
    n = len(r)
    r.add(sample(T0 + 50.0, 1.0))  # older than the newest: dropped
    assert len(r) == n
    r.add(sample(T0 + 99.9, 123.0))  # the same time again (a re-sent heading): replaces it
    assert len(r) == n and r.at(T0 + 99.9, now=T0 + 100, gap_s=2).sample.heading_deg == 123.0
    assert [s.t for s in r.window(T0 + 99.0, T0 + 99.35)] == pytest.approx(
        [T0 + 99.0, T0 + 99.1, T0 + 99.2, T0 + 99.3]
    )


def test_bearing_answer_wraps_and_refuses_without_a_heading() -> None:
    got = bearing_answer(
        20.0, heading_deg=350.0, heading_time=T0, correction_id=3, correction_deg=-1.2,
        mode="A", uncertainty_deg=0.2, requested=None, source="latest",
    )  # fmt: skip
    assert got["true_deg"] == pytest.approx(10.0)
    assert got["mode"] == "A" and got["correction_id"] == 3 and "detail" not in got
    none = bearing_answer(
        20.0, heading_deg=350.0, heading_time=T0, correction_id=3, correction_deg=-1.2,
        mode="V", uncertainty_deg=0.2, requested=T0, source="none",
    )  # fmt: skip
    assert none["true_deg"] is None and none["heading_deg"] is None and none["mode"] == "V"
    assert "no valid heading" in none["detail"]


# --------------------------------------------------------------------------------------------
# the survey table


def survey(states: list[str], threshold: float = 1.0) -> Survey:
    return Survey(1, "ceiling", states, 60.0, threshold, None, "open", "op", T0, None, None)


def reading(i: int, state: str, mean: float | None, samples: int = 600) -> SurveyReading:
    return SurveyReading(i, 1, state, T0 + i, T0 + i + 60, samples, mean, 0.3, 0.9, "op", T0)


def test_survey_shift_is_wrap_aware_and_the_largest_decides() -> None:
    s = survey(["compass only", "radar power on", "antenna rotating", "radiating"])
    rep = survey_report(
        s,
        [
            reading(1, "compass only", 359.8),
            reading(2, "radar power on", 0.3),
            reading(3, "antenna rotating", 359.1),
            reading(4, "radiating", 1.2),
        ],
    )
    shifts = [row["shift_deg"] for row in rep["rows"]]
    assert shifts[0] is None
    assert shifts[1:] == pytest.approx([0.5, -0.7, 1.4])
    assert rep["max_error_deg"] == pytest.approx(1.4)
    assert rep["worst_state"] == "radiating"
    assert rep["verdict"] == "relocate" and "Relocate" in rep["recommendation"]
    assert [row["exceeds"] for row in rep["rows"]] == [False, False, False, True]


def test_survey_keep_incomplete_and_newest_reading_counts() -> None:
    s = survey(["compass only", "radar on", "radiating"])
    rep = survey_report(s, [reading(1, "compass only", 100.0), reading(2, "radar on", 100.4)])
    assert rep["verdict"] == "incomplete" and rep["missing"] == ["radiating"]
    assert "still to record" in rep["recommendation"]
    rep = survey_report(
        s,
        [
            reading(1, "compass only", 100.0),
            reading(2, "radar on", 103.0),  # recorded again below: the newest counts
            reading(3, "radiating", 100.6),
            reading(4, "radar on", 100.4),
        ],
    )
    assert rep["verdict"] == "keep" and rep["complete"]
    assert rep["max_error_deg"] == pytest.approx(0.6)
    assert "Keep this position" in rep["recommendation"]
    no_base = survey_report(s, [reading(1, "radar on", 100.0)])
    assert (
        no_base["verdict"] == "incomplete" and "“compass only” first" in no_base["recommendation"]
    )
    # a recording without a single compass sample is no reading
    empty = survey_report(s, [reading(1, "compass only", None, samples=0)])
    assert empty["rows"][0]["recorded"] is False and empty["rows"][0]["samples"] == 0


def test_survey_exceeding_already_says_relocate_when_incomplete() -> None:
    s = survey(["compass only", "radar on", "radiating"], threshold=1.0)
    rep = survey_report(s, [reading(1, "compass only", 10.0), reading(2, "radar on", 12.5)])
    assert rep["verdict"] == "relocate" and rep["max_error_deg"] == pytest.approx(2.5)


# --------------------------------------------------------------------------------------------
# verification


def entry(
    i: int, heading: float, raw: float, error: float, compass: float, **kw: object
) -> VerificationEntry:
    return VerificationEntry(
        i, 1, T0 + i, 10.0, heading, raw, 1.0, 10, 1.5, 1, "A", 0.2, heading + 10, 0.0,
        error, compass, None, None, None, None, "op", T0, bool(kw.get("excluded", False)), None,
    )  # fmt: skip


def test_entry_values_wrap_both_ways() -> None:
    got = entry_values(
        heading_deg=350.0, heading_raw_deg=351.5, relative_deg=20.0, known_az_deg=9.8
    )
    assert got["true_deg"] == pytest.approx(10.0)
    assert got["error_deg"] == pytest.approx(0.2)
    assert got["compass_true_deg"] == pytest.approx(11.5)
    assert got["compass_error_deg"] == pytest.approx(1.7)
    negative = entry_values(
        heading_deg=5.0, heading_raw_deg=4.0, relative_deg=-10.0, known_az_deg=355.3
    )
    assert negative["true_deg"] == pytest.approx(355.0)
    assert negative["error_deg"] == pytest.approx(-0.3)


def test_verification_summary_against_the_published_figure() -> None:
    entries = [
        entry(1, 30.0, 31.2, 0.10, 1.20),
        entry(2, 150.0, 148.9, -0.20, -1.10),
        entry(3, 270.0, 270.9, 0.15, 0.90),
        entry(4, 272.0, 300.0, 5.00, 30.0, excluded=True),  # a mistyped bearing, left out
    ]
    sm = verification_summary(entries)
    assert sm["entries"] == 4 and sm["used"] == 3 and sm["excluded"] == 1
    assert sm["max_abs_error_deg"] == pytest.approx(0.2)
    assert sm["rms_error_deg"] == pytest.approx(math.sqrt((0.01 + 0.04 + 0.0225) / 3))
    assert sm["mean_error_deg"] == pytest.approx(0.05 / 3)
    assert sm["compass_max_abs_error_deg"] == pytest.approx(1.2)
    assert sm["headings"] == 3
    assert (
        sm["within_published"] is True and sm["published_max_error_deg"] == PUBLISHED_MAX_ERROR_DEG
    )
    assert sm["verdict"] == "within" and "0.20°" in sm["summary"]
    worse = verification_summary([*entries[:2], entry(5, 271.0, 271.0, 0.3, 0.3)])
    assert worse["within_published"] is False and worse["verdict"] == "exceeds"
    one_heading = verification_summary(
        [entry(1, 30.0, 31.0, 0.1, 1.0), entry(2, 35.0, 36.0, 0.1, 1.0)]
    )
    assert one_heading["headings"] == 1 and "at least three" in one_heading["summary"]
    assert verification_summary([])["verdict"] == "empty"


def test_distinct_headings_round_the_circle() -> None:
    assert distinct_headings([]) == 0
    assert distinct_headings([355.0, 5.0, 10.0]) == 1  # 355° and 5° are the same heading
    assert distinct_headings([30.0, 150.0, 270.0, 275.0]) == 3


def test_target_azimuth_is_the_geodesic_one() -> None:
    lat, lon = 37.7720, 128.9470
    north, d_north = target_azimuth(lat, lon, lat + 0.1, lon)
    assert north == pytest.approx(0.0, abs=1e-9) and d_north == pytest.approx(11_100, rel=0.01)
    g = Geodesic.WGS84.Direct(lat, lon, 123.4, 8000.0)
    az, dist = target_azimuth(lat, lon, g["lat2"], g["lon2"])
    assert az == pytest.approx(123.4, abs=1e-7) and dist == pytest.approx(8000.0, abs=1e-4)
    west, _ = target_azimuth(lat, lon, lat, lon - 0.1)
    assert 269.0 < west < 271.0  # [0, 360), not -90


def test_csv_cells_cannot_start_a_formula() -> None:
    assert _csv_cell("=HYPERLINK(1)") == "'=HYPERLINK(1)"
    assert _csv_cell("@cmd") == "'@cmd"
    assert _csv_cell("-1.5") == "-1.5"  # a number stays a number
    assert _csv_cell(-1.25) == "-1.25"
    assert _csv_cell(None) == "" and _csv_cell(True) == "yes"


def test_the_heading_history_kept_from_heading_events_answers_as_one_kept_from_samples() -> None:
    from app.engine import HeadingOutput

    events = [
        HeadingOutput(100.0 + 0.1 * k, 10.0 + k, 12.0 + k, 2.0, "A", 0.3, 7)
        for k in range(20)
        if k not in (8, 9)  # a gap, interpolated across
    ]
    events.append(HeadingOutput(103.0, None, None, None, "V", None, None))  # not valid
    events.append(HeadingOutput(103.0, 40.0, 42.0, 2.0, "E", 1.0, 7))  # replaces the V at 103
    from_events, from_samples = HeadingRing(), HeadingRing()
    for ev in events:
        from_events.add(ev)
        from_samples.add(HeadingSample.of(ev))
    from_events.add(HeadingOutput(math.nan, 1.0, 1.0, None, "A", None, None))  # dropped
    assert from_events.window(100.0, 103.0) == from_samples.window(100.0, 103.0)
    assert all(type(s) is HeadingSample for s in from_events.window(100.0, 103.0))
    for t in (100.0, 100.35, 100.85, 101.9, 103.0, 103.5):
        got = from_events.at(t, now=104.0, gap_s=5.0)
        assert got == from_samples.at(t, now=104.0, gap_s=5.0)
        assert type(got.sample) is HeadingSample
