"""The recorded-log format of DESIGN.md: `<t> <channel> <sentence>` per line."""

from __future__ import annotations

import itertools
from collections import Counter

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.nmea.logfile import (
    CHANNELS,
    CONFIRM_RECORDS,
    MAX_STEP_S,
    LogError,
    LogRecord,
    format_log_line,
    iter_log,
    parse_log_line,
)

HDG = "$IIHDG,123.4,0.0,E,,*78"


def test_a_record_line() -> None:
    assert parse_log_line(f"1746263000.125 compass {HDG}") == LogRecord(
        1746263000.125, "compass", HDG
    )
    assert parse_log_line(f"  12\tgps   {HDG}  \r\n") == LogRecord(12.0, "gps", HDG)
    txt = "$IITXT,01,01,01,CAL DONE 100 PCT*00"
    assert parse_log_line(f"3.5 compass {txt}") == LogRecord(3.5, "compass", txt)


@pytest.mark.parametrize("line", ["", "   ", "\n", "# recorded by satcompass", "  # note"])
def test_blank_and_comment_lines_are_ignored(line: str) -> None:
    assert parse_log_line(line) is None


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        ("12.5", "format"),
        ("12.5 gps", "format"),
        ("twelve gps $GPHDT,1.0,T*00", "bad_time"),
        ("1e3 gps $GPHDT,1.0,T*00", "bad_time"),
        ("nan gps $GPHDT,1.0,T*00", "bad_time"),
        ("inf gps $GPHDT,1.0,T*00", "bad_time"),
        ("1_000 gps $GPHDT,1.0,T*00", "bad_time"),
        ("9" * 400 + " gps $GPHDT,1.0,T*00", "bad_time"),
        ("12.5 radar $GPHDT,1.0,T*00", "bad_channel"),
        ("12.5 GPS $GPHDT,1.0,T*00", "bad_channel"),
    ],
)
def test_malformed_lines_are_errors_with_a_reason(line: str, reason: str) -> None:
    r = parse_log_line(line)
    assert isinstance(r, LogError) and r.reason == reason and r.text == line.rstrip()


def test_the_sentence_itself_is_not_judged_here() -> None:
    assert parse_log_line("1 acu garbage \x00 from the wire") == LogRecord(
        1.0, "acu", "garbage \x00 from the wire"
    )


def test_iter_log_numbers_lines_skips_comments_and_flags_time_going_back() -> None:
    log = [
        "# header",
        f"10.0 compass {HDG}",
        "",
        f"10.1 gps {HDG}",
        f"9.9 acu {HDG}",  # back in time: an outlier (the next record is in step), not fatal
        "10.1 radar x",
        f"10.1 acu {HDG}",  # equal t is fine; compared with the last kept record (10.1)
        f"10.2 compass {HDG}",
    ]
    skipped: dict[str, int] = {}
    out = list(iter_log(log, skipped))
    assert [(type(r).__name__, r.lineno) for r in out] == [
        ("LogRecord", 2),
        ("LogRecord", 4),
        ("LogError", 5),
        ("LogError", 6),
        ("LogRecord", 7),
        ("LogRecord", 8),
    ]
    errors = Counter(r.reason for r in out if isinstance(r, LogError))
    assert errors == {"time_outlier": 1, "bad_channel": 1}
    assert out[2] == LogError(
        "time_outlier",
        "t 9.9 is out of step with the log's time base and not confirmed",
        f"9.9 acu {HDG}",
    )
    assert skipped == {"comment": 1, "blank": 1}


def test_one_wild_timestamp_costs_one_line() -> None:
    log = [f"1.0 gps {HDG}", f"9e9 gps {HDG}", f"99999999999 gps {HDG}", f"2.0 gps {HDG}"]
    out = list(iter_log(log))
    # 9e9 is not a plain decimal; the huge t is an outlier: 2.0 goes on from 1.0
    assert [getattr(r, "reason", "ok") for r in out] == ["ok", "bad_time", "time_outlier", "ok"]


def _records(t0: float, n: int, step: float = 0.1) -> list[str]:
    return [f"{t0 + i * step:.1f} compass {HDG}" for i in range(n)]


def test_a_timestamp_a_day_ahead_is_one_outlier_and_the_rest_of_the_log_is_kept() -> None:
    day = 86_400.0
    log = [*_records(1000.0, 50), f"{1005.0 + day} gps {HDG}", *_records(1005.0, 500)]
    out = list(iter_log(log))
    assert len(out) == len(log)
    assert [r.lineno for r in out if isinstance(r, LogError)] == [51]
    assert out[50].reason == "time_outlier"  # type: ignore[union-attr]
    kept = [r for r in out if isinstance(r, LogRecord)]
    assert len(kept) == 550 and kept[-1].t == pytest.approx(1054.9)
    assert not any(r.new_base for r in kept)


@pytest.mark.parametrize("second_day", [86_400.0, -86_400.0], ids=["next day", "day before"])
def test_a_log_concatenated_from_two_days_moves_the_time_base(second_day: float) -> None:
    """CONFIRM_RECORDS records in step with the first of the second day confirm it: every line
    of both days is kept, and the first of the second day says that the time base moved."""
    first = _records(5000.0, 100)
    second = _records(5000.0 + second_day, 100)
    out = list(iter_log(["# day 1", *first, "# day 2", *second]))
    assert all(isinstance(r, LogRecord) for r in out) and len(out) == 200
    assert [r.lineno for r in out] == sorted(r.lineno for r in out)
    rebased = [r for r in out if isinstance(r, LogRecord) and r.new_base]
    assert [r.lineno for r in rebased] == [103]  # the first record of day 2


def test_a_jump_confirmed_by_fewer_records_than_needed_is_outliers() -> None:
    # the candidate and CONFIRM_RECORDS - 1 records in step with it: one short of a new base
    wild = [f"{9000.0 + i} gps {HDG}" for i in range(CONFIRM_RECORDS)]
    log = _records(100.0, 5) + wild + _records(100.5, 5)
    out = list(iter_log(log))
    reasons = [getattr(r, "reason", "ok") for r in out]
    assert reasons == ["ok"] * 5 + ["time_outlier"] * CONFIRM_RECORDS + ["ok"] * 5
    # at the end of the log, a jump not yet confirmed is outliers too
    out = list(iter_log(_records(100.0, 5) + wild))
    assert [getattr(r, "reason", "ok") for r in out][5:] == ["time_outlier"] * CONFIRM_RECORDS


def test_a_gap_within_max_step_is_no_outlier() -> None:
    log = [f"0 gps {HDG}", f"{MAX_STEP_S} gps {HDG}", f"{2 * MAX_STEP_S + 0.5} gps {HDG}"]
    out = list(iter_log(log))
    assert [getattr(r, "reason", "ok") for r in out] == ["ok", "ok", "time_outlier"]


def test_format_log_line() -> None:
    assert format_log_line(1746263000.125, "acu", "$PSATS,,S,0,,,,,,,*3D") == (
        "1746263000.125 acu $PSATS,,S,0,,,,,,,*3D"
    )
    assert format_log_line(1e-7, "gps", "$X") == "0.0000001 gps $X"
    assert format_log_line(1e22, "gps", "$X") == "10000000000000000000000 gps $X"
    for bad in [(float("nan"), "gps", "$X"), (1.0, "radar", "$X"), (1.0, "gps", "$X\r\n"),
                (1.0, "gps", ""), (1.0, "gps", " $X")]:  # fmt: skip
        with pytest.raises(ValueError):
            format_log_line(*bad)  # type: ignore[arg-type]


@settings(max_examples=300, deadline=None)
@given(
    t=st.floats(allow_nan=False, allow_infinity=False),
    channel=st.sampled_from(CHANNELS),
    sentence=st.text(st.characters(min_codepoint=0x21, max_codepoint=0x7E), min_size=1)
    | st.text(st.characters(min_codepoint=0x20, max_codepoint=0x7E), min_size=1).map(
        lambda s: "$" + s.strip() if s.strip() else "$"
    ),
)
def test_format_then_parse_gives_back_exactly_the_same_record(
    t: float, channel: str, sentence: str
) -> None:
    line = format_log_line(t, channel, sentence)  # type: ignore[arg-type]
    assert parse_log_line(line) == LogRecord(t, channel, sentence)  # type: ignore[arg-type]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.text(max_size=60), max_size=20))
def test_any_text_never_raises(lines: list[str]) -> None:
    for r in iter_log(lines):
        assert isinstance(r, (LogRecord, LogError))


_TIMES = st.one_of(
    st.integers(0, 30).map(str),
    st.integers(-(10**9), 10**9).map(str),
    st.sampled_from(["nan", "x"]),
)
_LINES = st.one_of(
    st.builds(lambda t, c: f"{t} {c} {HDG}", _TIMES, st.sampled_from(["compass", "radar"])),
    st.sampled_from(["", "# c", "two words"]),
)


@settings(max_examples=400, deadline=None)
@given(st.lists(_LINES, max_size=80))
def test_iter_log_gives_one_item_per_line_in_the_order_of_the_log(lines: list[str]) -> None:
    skipped: dict[str, int] = {}
    out = list(iter_log(lines, skipped))
    assert len(out) + sum(skipped.values()) == len(lines)
    linenos = [r.lineno for r in out]
    assert linenos == sorted(set(linenos))
    kept = [r for r in out if isinstance(r, LogRecord)]
    for a, b in itertools.pairwise(kept):
        assert b.t >= a.t or b.new_base
