"""`satcompass replay` reads its whole log, whatever the log holds: every line is either fed
to the pipeline or counted as skipped, by reason, and the replay never ends early."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.cli import main
from app.replay import _Reader, replay
from app.runtime import Runtime

HDT = "$HCHDT,10.0,T*18"
GGA = "$GPGGA,120000.00,3812.0000,N,12836.0000,E,1,08,0.9,20.0,M,0.0,M,,*6A"


def _fed(lines: list[str]) -> tuple[list[tuple[float, str]], object]:
    """What the pipeline was fed (t, channel), and the report."""
    seen: list[tuple[float, str]] = []
    orig = Runtime.feed_at

    def recording(self: Runtime, t: float, role: str, result: object, raw: str) -> None:
        seen.append((t, role))
        orig(self, t, role, result, raw)

    Runtime.feed_at = recording  # type: ignore[method-assign]
    try:
        report = replay(lines)
    finally:
        Runtime.feed_at = orig  # type: ignore[method-assign]
    return seen, report


def test_three_hundred_lines_with_nothing_kept_do_not_end_the_replay() -> None:
    """The old reader stopped at the first 256 lines in a row with nothing kept."""
    noise = ["# a comment", "", "\x00\x17garbage", "12 radar x", "nan compass $X"] * 60
    lines = [f"{i * 0.1:.1f} compass {HDT}" for i in range(10)]
    lines += noise + [f"{1 + i * 0.1:.1f} compass {HDT}" for i in range(10)]
    seen, report = _fed(lines)
    assert len(seen) == 20 and seen[-1][0] == pytest.approx(1.9)
    assert report.lines == len(lines)  # type: ignore[attr-defined]
    assert report.skipped == {  # type: ignore[attr-defined]
        "comment": 60,
        "blank": 60,
        "malformed": 60,
        "unknown_channel": 60,
        "bad_time": 60,
    }


def test_a_timestamp_a_day_ahead_loses_one_line_not_the_rest_of_the_log() -> None:
    lines = [f"{100 + i * 0.1:.1f} compass {HDT}" for i in range(50)]
    lines.insert(20, f"{86_500:.1f} compass {HDT}")
    seen, report = _fed(lines)
    assert len(seen) == 50 and seen[-1][0] == pytest.approx(104.9)
    assert report.skipped == {"time_outlier": 1}  # type: ignore[attr-defined]
    assert report.rejected == 1  # type: ignore[attr-defined]


def test_a_log_of_two_days_replays_both_days(tmp_path: Path, capsys: pytest.CaptureFixture[str]):  # type: ignore[no-untyped-def]
    day1 = [f"{1000 + i * 0.1:.1f} compass {HDT}" for i in range(100)]
    day2 = [f"{1000 + 86_400 + i * 0.1:.1f} compass {HDT}" for i in range(100)]
    path = tmp_path / "two-days.log"
    path.write_text("\n".join(["# day 1", *day1, "# day 2", *day2]) + "\n")
    assert main(["replay", str(path), "--json"]) == 0
    out = capsys.readouterr()
    got = json.loads(out.out)
    assert got["lines"] == 202 and got["skipped"] == {"comment": 2}
    assert got["final"]["t"] == pytest.approx(1000 + 86_400 + 9.9)
    # the summary line on stderr says what was read and skipped
    assert out.err.strip().splitlines()[-1] == (
        "satcompass replay: 202 lines read, 200 sentences; skipped: comment 2"
    )


# ---------------------------------------------------------------------------------------------
# the property: lines read == lines in the file, whatever the mix

_NOISE = st.text(
    alphabet=st.characters(blacklist_characters="\r\n", blacklist_categories=("Cs",)),
    max_size=40,
)
_T = st.one_of(
    st.floats(0, 50).map(lambda x: f"{x:.2f}"),  # in step, mostly
    st.floats(-1e12, 1e12, allow_nan=False).map(lambda x: f"{x:.3f}"),  # wild
    st.sampled_from(["nan", "inf", "-1e5", "٣.٥", "1_0", "+2", ".5"]),
)
_SENTENCE = st.sampled_from([HDT, GGA, "$PSATS,,T,1,KOREASAT5,113.0,214.5,,,45.0,*1F", "x y z"])
_LINE = st.one_of(
    st.builds(
        lambda t, c, s: f"{t} {c} {s}", _T, st.sampled_from(["compass", "gps", "acu"]), _SENTENCE
    ),
    st.builds(
        lambda t, c, s: f"{t}\t{c}\t{s}  ", _T, st.sampled_from(["compass", "radar"]), _SENTENCE
    ),
    st.just(""),
    st.just("   \t"),
    _NOISE.map(lambda s: "#" + s),
    _NOISE,
)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(_LINE, max_size=600))
def test_the_reader_accounts_for_every_line(lines: list[str]) -> None:
    skipped: dict[str, int] = {}
    reader = _Reader(skipped)
    kept = list(reader.records(lines))
    assert reader.lines == len(lines)
    assert len(kept) + sum(skipped.values()) == len(lines)
    # kept times never go back within one time base
    for (t0, *_), (t1, _, _, new_base) in itertools.pairwise(kept):
        assert t1 >= t0 or new_base


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(_LINE, max_size=400))
def test_a_replay_reads_every_line_of_its_file(
    tmp_path_factory: pytest.TempPathFactory, lines: list[str]
) -> None:
    path = tmp_path_factory.mktemp("prop") / "mix.log"
    path.write_text("".join(line + "\n" for line in lines), encoding="utf-8")
    with open(path, encoding="utf-8", errors="replace", newline="") as f:
        seen, report = [], None
        orig = Runtime.feed_at

        def recording(self: Runtime, t: float, role: str, result: object, raw: str) -> None:
            seen.append((t, role))
            orig(self, t, role, result, raw)

        Runtime.feed_at = recording  # type: ignore[method-assign]
        try:
            report = replay(f)
        finally:
            Runtime.feed_at = orig  # type: ignore[method-assign]
    assert report.lines == len(lines)
    assert len(seen) + sum(report.skipped.values()) == len(lines)
    assert report.sentences == len(lines) - report.skipped.get("blank", 0) - report.skipped.get(
        "comment", 0
    )
