"""The log-file source: recorded logs replayed at real time or N× speed, channel -> role."""

from __future__ import annotations

import time
from pathlib import Path

from app.config import LogSourceConfig
from app.devices import build_source
from app.devices.base import Received
from app.devices.logreplay import LogSource
from app.nmea.build import hdg, psats
from app.nmea.logfile import format_log_line
from app.nmea.sentences import HDG, PSATS, Rejected
from tests.conftest import run, until

STATUS = PSATS(None, "T", True, "KS5", 113.0, 45.0, None, None, 43.0, 9.0)


def write_log(path: Path) -> None:
    lines = [
        "# a recorded log",
        format_log_line(1000.0, "compass", hdg(10.0, 0.0, None, "II")),
        format_log_line(1000.5, "acu", psats(STATUS)),
        "",
        "1000.6 radar $XXHDT,1,T*00",  # bad channel: counted, not fatal
        format_log_line(1001.0, "compass", "$IIHDG,garbage*00"),
        format_log_line(1002.0, "compass", hdg(12.0, 0.0, None, "II")),
    ]
    path.write_text("\n".join(lines) + "\n")


def test_log_replays_at_n_times_speed_with_channel_as_role(tmp_path: Path) -> None:
    log = tmp_path / "run.log"
    write_log(log)

    async def main() -> None:
        got: list[Received] = []
        src = LogSource("replay", None, got.append, path=str(log), speed=10.0)
        t0 = time.monotonic()
        src.start()
        try:
            await until(lambda: src.state == "done")
        finally:
            elapsed = time.monotonic() - t0
            await src.stop()
        assert [r.role for r in got] == ["compass", "acu", "compass", "compass"]
        assert isinstance(got[0].result, HDG) and got[0].result.heading_deg == 10.0
        assert isinstance(got[1].result, PSATS) and got[1].result == STATUS
        assert isinstance(got[2].result, Rejected)
        # 2 s of log at 10x: paced, not dumped (a lower bound only)
        assert elapsed >= 0.18
        assert got[3].t_received - got[0].t_received >= 0.18
        h = src.health()
        assert h["state"] == "done"
        assert h["rejected"]["log.bad_channel"] == 1
        assert h["accepted"] == 3
        assert "end of log (4 records)" in h["last_error"]

    run(main)


def test_log_with_role_plays_only_that_channel_and_loops(tmp_path: Path) -> None:
    log = tmp_path / "run.log"
    write_log(log)

    async def main() -> None:
        got: list[Received] = []
        cfg = LogSourceConfig(
            name="acu-log", role="acu", kind="log", path=str(log), speed=1000, loop=True
        )
        src = build_source(cfg, got.append)
        src.start()
        try:
            await until(lambda: len(got) >= 3)
        finally:
            await src.stop()
        assert all(r.role == "acu" and r.result == STATUS for r in got)
        assert src.health()["state"] == "stopped"

    run(main)


def test_missing_log_is_an_error_in_health_not_a_crash(tmp_path: Path) -> None:
    async def main() -> None:
        src = LogSource("replay", None, lambda r: None, path=str(tmp_path / "none.log"))
        src.start()
        try:
            await until(lambda: src.health()["last_error"] is not None)
            assert "no such file" in src.health()["last_error"]
            assert src.state in ("down", "connecting")
        finally:
            await src.stop()

    run(main)


def test_every_line_is_played_or_counted_and_a_wild_time_or_a_new_day_stops_nothing(
    tmp_path: Path,
) -> None:
    """300 lines with nothing to play, a timestamp a day ahead, and a second day appended:
    every record is played (the second day at once, not after a day's wait), and the health
    says how many lines were read and what was skipped, by reason."""
    day = 86_400.0
    sentence = hdg(10.0, 0.0, None, "II")
    first = [format_log_line(1000.0 + i * 0.01, "compass", sentence) for i in range(20)]
    wild = [format_log_line(1000.2 + day, "compass", sentence)]
    gap = ["# nothing here", "", "junk line"] * 100
    more = [format_log_line(1000.3 + i * 0.01, "compass", sentence) for i in range(20)]
    second = [format_log_line(1000.0 + day + i * 0.01, "compass", sentence) for i in range(20)]
    lines = first + wild + gap + more + second
    log = tmp_path / "long.log"
    log.write_text("\n".join(lines) + "\n")

    async def main() -> None:
        got: list[Received] = []
        src = LogSource("replay", None, got.append, path=str(log), speed=10.0)
        src.start()
        try:
            await until(lambda: src.state == "done", within=6.0)
        finally:
            await src.stop()
        assert len(got) == 60
        detail = src.health()["detail"]
        assert detail["lines"] == len(lines)
        assert detail["skipped"] == {
            "comment": 100,
            "blank": 100,
            "malformed": 100,  # "junk line": not three fields
            "time_outlier": 1,
        }
        assert src.health()["rejected"]["log.time_outlier"] == 1

    run(main)
