"""The recorded-log format of DESIGN.md: `<t> <channel> <sentence>` per line."""

from __future__ import annotations

from collections import Counter

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.nmea.logfile import (
    CHANNELS,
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
        f"9.9 acu {HDG}",  # back in time: an error, not fatal
        "10.1 radar x",
        f"10.1 acu {HDG}",  # equal t is fine; compared with the last kept record (10.1)
        f"10.2 compass {HDG}",
    ]
    out = list(iter_log(log))
    assert [(type(r).__name__, r.lineno) for r in out] == [
        ("LogRecord", 2),
        ("LogRecord", 4),
        ("LogError", 5),
        ("LogError", 6),
        ("LogRecord", 7),
        ("LogRecord", 8),
    ]
    errors = Counter(r.reason for r in out if isinstance(r, LogError))
    assert errors == {"t_decreasing": 1, "bad_channel": 1}
    assert out[2] == LogError("t_decreasing", "t 9.9 is below the previous 10.1", f"9.9 acu {HDG}")


def test_one_wild_timestamp_costs_one_line() -> None:
    log = [f"1.0 gps {HDG}", f"9e9 gps {HDG}", f"99999999999 gps {HDG}", f"2.0 gps {HDG}"]
    out = list(iter_log(log))
    # 9e9 is not a plain decimal; the huge but valid t is kept, and then 2.0 goes back in time
    assert [getattr(r, "reason", "ok") for r in out] == ["ok", "bad_time", "ok", "t_decreasing"]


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
