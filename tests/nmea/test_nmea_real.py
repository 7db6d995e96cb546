"""The codec on sentences nobody here wrote: gpsd's regression logs and other parsers' tests.

The corpus is third-party data and is not in this repository: it lives in the steering
repository's ``shared/real-nmea/`` (CI lays ``shared/`` beside the clone; set
``SATCOMPASS_REAL_NMEA`` to point elsewhere), and these tests skip, saying so, where it is
absent. ``*.nmea`` there are the NMEA lines of gpsd's ``test/daemon/*.log`` captures from real
receivers and compasses, and ``*.chk`` beside each is gpsd's own report of the same capture (the
sentences it took, echoed, and its TPV/ATT objects); ``other_parsers.nmea`` holds the test
sentences of pynmea2, go-nmea and the Rust ``nmea`` crate. Its README.md names every source and
carries the licences. Lines starting with ``#`` are comments (as in gpsd's logs and our recorded
logs); every other line is one sentence. What we decided about them is ours and is here:
``tests/nmea/nmea_real_expected.toml``.

What is checked:

* every sentence decodes (a typed value, :class:`NoData` or :class:`Unknown`), or is rejected
  as ``nmea_real_expected.toml`` says: per file and reason, the exact count, each entry with the
  decision and why; a rejection not listed, or a listed one that no longer happens, fails;
* the sentences gpsd took and decoded into a fix are never rejected here, unless listed;
* the framer, with its default limit, drops none of the lines gpsd took;
* position, time, speed and course agree with gpsd's TPV objects, and headings with its ATT
  objects (tolerances below).

Run it as a script for the figures: ``.venv/bin/python tests/nmea/test_nmea_real.py``.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import sys
import tomllib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import pytest

if __name__ == "__main__":  # run as a script from the repository root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from app.devices.base import HealthTracker
from app.nmea import (
    GGA,
    GLL,
    GNS,
    HDT,
    RMC,
    VTG,
    Framer,
    NoData,
    ParseResult,
    Rejected,
    Unknown,
    parse,
)
from tests.conftest import ROOT

EXPECTED = Path(__file__).parent / "nmea_real_expected.toml"
OTHERS = "other_parsers.nmea"


def _corpus_dir() -> Path:
    env = os.environ.get("SATCOMPASS_REAL_NMEA")
    if env:
        return Path(env)
    for candidate in (ROOT.parent / "shared" / "real-nmea", Path("/work/shared/real-nmea")):
        if candidate.is_dir():
            return candidate
    return ROOT.parent / "shared" / "real-nmea"


REAL = _corpus_dir()
HAVE_CORPUS = (REAL / "README.md").is_file()
pytestmark = pytest.mark.skipif(
    not HAVE_CORPUS, reason=f"the real-sentence corpus is not at {REAL} (docs/nmea.md)"
)

# Tolerances against gpsd's report. gpsd prints latitude/longitude with 9 decimals, time with
# milliseconds, speed (m/s) with 3 decimals, course with 4, heading with 3: a value of ours
# agrees when it is within half of gpsd's last printed digit plus the float error, i.e.
POS_TOL_DEG = 1e-8  # ~1 mm
TIME_TOL_S = 0.0006
SPEED_TOL_MS = 0.0006
COURSE_TOL_DEG = 0.0001
HEADING_TOL_DEG = 0.0006
KN_TO_MS = 1852.0 / 3600.0


def sentences(path: Path) -> list[str]:
    """The sentence lines of a corpus file: every line that is not blank and not a comment."""
    out = []
    for line in path.read_text(encoding="utf-8").split("\n"):
        if line and not line.startswith("#"):
            out.append(line)
    return out


def corpus_files() -> list[Path]:
    return sorted(REAL.glob("*.nmea")) if HAVE_CORPUS else []


def expected_rejections() -> Counter[tuple[str, str]]:
    doc = tomllib.loads(EXPECTED.read_text(encoding="utf-8"))
    out: Counter[tuple[str, str]] = Counter()
    for entry in doc["rejection"]:
        assert entry["why"].strip(), entry
        out[(entry["file"], entry["reason"])] += int(entry["count"])
    return out


def rejections() -> tuple[Counter[tuple[str, str]], dict[tuple[str, str], str]]:
    got: Counter[tuple[str, str]] = Counter()
    example: dict[tuple[str, str], str] = {}
    for path in corpus_files():
        for line in sentences(path):
            r = parse(line)
            if isinstance(r, Rejected):
                key = (path.name, r.reason)
                got[key] += 1
                example.setdefault(key, f"{line}  ({r.detail})")
    return got, example


# ----------------------------------------------------------------------------------------------
# gpsd's report, walked cycle by cycle


@dataclass
class Comparison:
    """What the walk over the .chk files found (counts, and the first disagreements)."""

    gpsd_took: int = 0  # sentences gpsd echoed
    taken_rejected: Counter[str] = field(default_factory=Counter)  # of those, rejected here
    fixes: int = 0  # TPV objects with a position
    fixes_matched: int = 0  # ... and one of our sentences of that cycle at that time and place
    fixes_missed: int = 0  # ... and none of ours with a position at that time
    times: int = 0  # TPV times compared
    speeds: int = 0
    courses: int = 0
    headings: int = 0
    disagreements: list[str] = field(default_factory=list)


def _seconds_of_day(iso: str) -> tuple[tuple[int, int, int], float]:
    date, clock = iso.rstrip("Z").split("T")
    y, m, d = (int(x) for x in date.split("-"))
    hh, mm, ss = clock.split(":")
    return (y, m, d), int(hh) * 3600 + int(mm) * 60 + float(ss)


_POSITION = (GGA, RMC, GNS, GLL)


def _has_fix(r: ParseResult) -> bool:
    if isinstance(r, GGA):
        return r.quality > 0 and r.lat_deg is not None
    if isinstance(r, RMC | GLL):
        return r.valid and r.lat_deg is not None
    if isinstance(r, GNS):
        return r.valid and r.lat_deg is not None
    return False


def compare_with_gpsd(expected: Counter[tuple[str, str]]) -> Comparison:
    c = Comparison()
    for path in corpus_files():
        chk = path.with_suffix(".chk")
        if not chk.exists():
            continue
        cycle: list[ParseResult] = []
        recent: list[ParseResult] = []  # our position sentences, the last few
        headings: list[float] = []
        for line in chk.read_text(encoding="utf-8").splitlines():
            if not line or line.startswith("#"):
                continue
            if line[0] in "$!":
                if not (line.isascii() and line.isprintable()):
                    continue  # a binary packet gpsd echoed (Ashtech's $PASHR,MCA...): not NMEA
                c.gpsd_took += 1
                r = parse(line)
                if isinstance(r, Rejected):
                    c.taken_rejected[f"{path.name}:{r.reason}"] += 1
                cycle.append(r)
                if isinstance(r, _POSITION):
                    recent = [*recent[-7:], r]
                if isinstance(r, HDT):
                    headings.append(r.heading_deg)
                continue
            if line[0] != "{":
                continue
            obj = json.loads(line)
            if obj["class"] == "ATT" and "heading" in obj:
                if headings:  # the ATT of the last HDT gpsd took
                    c.headings += 1
                    mine = headings[-1]
                    if abs(mine - obj["heading"]) > HEADING_TOL_DEG:
                        c.disagreements.append(f"{path.name}: heading {mine} vs {obj}")
                headings = []
                continue
            if obj["class"] != "TPV":
                continue
            _compare_tpv(c, path.name, obj, cycle, recent)
            cycle = []
    return c


_ROLLOVER_DAYS = 1024 * 7  # gpsd moves the dates of old captures by GPS week rollovers
# (by 1024 weeks, or a day more): a date of gpsd's more than a year from ours is not compared


def _same_date(ours: tuple[int, int, int], gpsd: tuple[int, int, int]) -> bool:
    days = (_dt.date(*gpsd) - _dt.date(*ours)).days
    return days % _ROLLOVER_DAYS == 0


def _compare_tpv(
    c: Comparison, name: str, tpv: dict, cycle: list[ParseResult], recent: list[ParseResult]
) -> None:
    """One TPV with a position against our sentences: those of its cycle (since the last TPV)
    and the last few position sentences before (gpsd reports a fix again after a GSA...)."""
    if "time" not in tpv or "lat" not in tpv or tpv.get("mode", 0) < 2:
        return
    date, tod = _seconds_of_day(tpv["time"])
    at_time = [
        r
        for r in recent
        if isinstance(r, _POSITION) and r.time_s is not None and abs(r.time_s - tod) <= TIME_TOL_S
    ]
    c.fixes += 1
    fixes = [r for r in at_time if _has_fix(r)]
    if not fixes:
        c.fixes_missed += 1
        c.disagreements.append(f"{name}: no fix of ours for {tpv} in {recent}")
        return
    c.times += 1
    dates = {r.date for r in recent if isinstance(r, RMC) and r.date is not None}
    if dates and not any(_same_date(d, date) or abs(d[0] - date[0]) > 1 for d in dates):
        c.disagreements.append(f"{name}: date {dates} vs {tpv['time']}")
    if any(
        abs(r.lat_deg - tpv["lat"]) <= POS_TOL_DEG and abs(r.lon_deg - tpv["lon"]) <= POS_TOL_DEG  # type: ignore[operator]
        for r in fixes
    ):
        c.fixes_matched += 1
    else:
        c.disagreements.append(
            f"{name}: position {[(r.lat_deg, r.lon_deg) for r in fixes]} vs {tpv}"
        )
    speeds = [
        r.sog_kn * KN_TO_MS for r in cycle if isinstance(r, RMC | VTG) and r.sog_kn is not None
    ]
    if "speed" in tpv and speeds:
        c.speeds += 1
        if not any(abs(v - tpv["speed"]) <= SPEED_TOL_MS for v in speeds):
            c.disagreements.append(f"{name}: speed {speeds} vs {tpv}")
    courses = [
        v
        for r in cycle
        if (
            v := r.cog_deg if isinstance(r, RMC) else r.cog_true_deg if isinstance(r, VTG) else None
        )
        is not None
    ]
    if "track" in tpv and courses:
        c.courses += 1
        if not any(abs(v - tpv["track"]) <= COURSE_TOL_DEG for v in courses):
            c.disagreements.append(f"{name}: course {courses} vs {tpv}")


def framer_drops() -> Counter[str]:
    """What a default Framer drops of each file's sentence lines sent as one CR LF stream."""
    drops: Counter[str] = Counter()
    for path in corpus_files():
        f = Framer()
        data = "".join(f"{s}\r\n" for s in sentences(path)).encode("ascii")
        f.feed(data)
        f.flush()
        for reason, n in f.dropped.items():
            drops[f"{path.name}:{reason}"] += n
    return drops


def framer_drops_of_taken() -> Counter[str]:
    """What a default Framer drops of the sentences gpsd took (its .chk echo)."""
    drops: Counter[str] = Counter()
    for path in corpus_files():
        chk = path.with_suffix(".chk")
        if not chk.exists():
            continue
        took = [
            x
            for x in chk.read_text(encoding="utf-8").split("\n")
            if x[:1] in ("$", "!") and x.isascii() and x.isprintable()
        ]
        f = Framer()
        lines = f.feed("".join(f"{s}\r\n" for s in took).encode("ascii"))
        for reason, n in f.dropped.items():
            drops[f"{path.name}:{reason}"] += n
        if lines != took:
            drops[f"{path.name}:changed"] += 1
    return drops


# ----------------------------------------------------------------------------------------------
# the tests


def test_the_corpus_is_there_and_names_its_sources() -> None:
    files = corpus_files()
    assert len(files) > 50 and any(p.name == OTHERS for p in files)
    for path in files:
        lines = path.read_text(encoding="utf-8").split("\n")
        assert lines[0].startswith("# Source:"), path
        sources = [x for x in lines if x.startswith(("# Source: github", "# Repository:"))]
        assert sources and all(" commit " in x for x in sources), path
    for chk in REAL.glob("*.chk"):
        head = chk.read_text(encoding="utf-8").split("\n")[:2]
        assert head[0].startswith("# Source:") and " commit " in head[1], chk
    assert "BSD" in (REAL / "README.md").read_text(encoding="utf-8")


def test_every_real_sentence_decodes_or_is_a_listed_rejection() -> None:
    got, example = rejections()
    expected = expected_rejections()
    unlisted = {k: (n, example[k]) for k, n in got.items() if expected.get(k) != n}
    gone = {k: n for k, n in expected.items() if n and k not in got}
    assert unlisted == {} and gone == {}


def test_no_sentence_gpsd_took_is_rejected_unless_listed() -> None:
    expected = expected_rejections()
    c = compare_with_gpsd(expected)
    assert c.gpsd_took > 10_000
    unlisted = {k: n for k, n in c.taken_rejected.items() if tuple(k.split(":")) not in expected}
    assert unlisted == {}


def test_positions_times_speeds_courses_and_headings_agree_with_gpsd() -> None:
    doc = tomllib.loads(EXPECTED.read_text(encoding="utf-8"))
    c = compare_with_gpsd(expected_rejections())
    kinds = Counter(" ".join(d.split()[:2]) for d in c.disagreements)
    allowed = {f"{e['file']}: {e['what']}": e["count"] for e in doc["gpsd_differs"]}
    assert all(e["why"].strip() for e in doc["gpsd_differs"])
    assert dict(kinds) == allowed
    assert c.fixes > 4000 and c.fixes_matched == c.times
    assert c.speeds > 2000 and c.courses > 1000 and c.headings > 0


def test_the_default_framer_drops_none_of_the_sentences_gpsd_took() -> None:
    assert framer_drops_of_taken() == Counter()
    # of all the captures' lines it drops only the first halves of lines holding two sentences,
    # cut short by the second (an overrun in the capture): the second is kept
    assert framer_drops() == Counter(
        {
            "gp-320fw-2019-04-07-coldboot.nmea:truncated": 5,
            "isync.nmea:truncated": 1,
            "triton400.nmea:truncated": 1,
        }
    )


def test_null_sentences_of_a_real_compass_are_no_data_not_malformed() -> None:
    # hemi.log: a Hemisphere GNSS compass before its fix sends $GPHDT,,T (211 in the capture)
    results = [parse(s) for s in sentences(REAL / "hemi.nmea")]
    assert Counter(type(r).__name__ for r in results if isinstance(r, NoData)) == {"NoData": 211}
    assert not any(isinstance(r, Rejected) for r in results)
    assert any(isinstance(r, Unknown) for r in results)


def test_a_receiver_without_checksums_decodes_where_the_source_allows_it() -> None:
    lines = [s for s in sentences(REAL / "hp58534a.nmea") if "*" not in s]
    assert len(lines) == 13
    decoded = [parse(s, allow_no_checksum=True) for s in lines]
    assert not any(isinstance(r, Rejected) for r in decoded)
    assert any(isinstance(r, GGA) and r.quality == 1 for r in decoded)


@pytest.mark.parametrize("path", corpus_files(), ids=lambda p: p.name)
def test_no_real_sentence_is_an_internal_error(path: Path) -> None:
    for line in sentences(path):
        r = parse(line)
        assert not (isinstance(r, Rejected) and r.reason == "internal"), (line, r)


if __name__ == "__main__":
    got, example = rejections()
    expected = expected_rejections() if EXPECTED.exists() else Counter()
    total = sum(len(sentences(p)) for p in corpus_files())
    print(f"sentences: {total} in {len(corpus_files())} files; rejected {sum(got.values())}")
    for k, n in sorted(got.items()):
        mark = "" if expected.get(k) == n else "   <-- not as listed"
        print(f"  {n:5d} {k[0]} {k[1]}: {example[k][:110]}{mark}")
    c = compare_with_gpsd(expected)
    print(f"gpsd took {c.gpsd_took}; rejected here {sum(c.taken_rejected.values())}")
    for k, n in sorted(c.taken_rejected.items()):
        print(f"  {n:5d} {k}")
    print(
        f"fixes {c.fixes} matched {c.fixes_matched} missed {c.fixes_missed}; times {c.times} "
        f"speeds {c.speeds} courses {c.courses} headings {c.headings}"
    )
    kinds = Counter(" ".join(d.split()[:2]) for d in c.disagreements)
    for kind, n in sorted(kinds.items()):
        print(f"  {n:5d} {kind}")
    for d in c.disagreements:
        if " speed " not in d:
            print("  ", d[:300])
    print(f"disagreements: {len(c.disagreements)}")
    print("framer drops (all lines):", dict(framer_drops()))
    print("framer drops (lines gpsd took):", dict(framer_drops_of_taken()))


def test_a_source_counts_no_data_and_not_decoded_apart_from_malformed_in_a_real_log() -> None:
    # a source's health over hemi.log (null HDT/GGA/VTG before the fix, then data) plus one
    # damaged line: null sentences are no data, ZDA not decoded, only the damage malformed

    health = HealthTracker("hemi", "compass", "test", lambda: 1.0)
    for line in [*sentences(REAL / "hemi.nmea"), "$GPHDT,274.07,T*04"]:
        health.count(1.0, parse(line))
    h = health.as_dict()
    assert h["no_data"] == 211 and h["ignored"] > 0 and h["accepted"] > 0
    assert h["rejected"] == {"checksum": 1}
