"""Log-file "transport": plays a recorded log (``<t> <channel> <sentence>``) as if live.

Records are delivered at the pace of their timestamps divided by ``speed`` (1 = real time,
10 = ten times faster), each with the *current* wall-clock time as ``t_received`` (the runtime
treats it like any live source) and the record's channel as its role. With a configured role
only that channel is played. Every line is accounted for: a malformed log line or a time
outlier is counted (``rejected['log.<reason>']``), never fatal, and the health's ``detail``
holds ``lines`` (read in this pass) and ``skipped`` (every line not played, by reason:
``blank``, ``comment``, ``malformed``, ``bad_time``, ``unknown_channel``, ``time_outlier``
as the replay JSON names them, and ``other_role``). The log's time base is read as :class:`app.nmea.logfile.TimeLine` says: a
single wild timestamp is an outlier; where a new time base starts (a log concatenated from two
days), playing goes on at once from there rather than waiting out the jump. At the end the
source is ``done``, or starts over with ``loop``.

(``satcompass replay`` does not use this: it feeds the same runtime straight from the file, as
fast as possible, under the log's own clock; see app/replay.py.)
"""

from __future__ import annotations

import asyncio
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, Literal

from pydantic import Field

from app.devices.base import Finished, Link, OnData, Role, Sink, Source
from app.devices.driver import Driver, SourceBase
from app.nmea.logfile import SKIPPED_AS, LogError, iter_log
from app.nmea.parse import parse


def _lines(path: Path) -> Iterator[str]:
    """The file's lines, read lazily (a 24-hour log need not fit in memory)."""
    with path.open("r", encoding="utf-8", errors="replace") as f:
        yield from f


class _FileLink(Link):
    def __init__(self, path: Path) -> None:
        self.path = path

    async def pump(self, on_data: OnData, no_data_timeout_s: float) -> None:  # pragma: no cover
        raise NotImplementedError  # LogSource drives its own session

    async def write(self, data: bytes) -> None:
        raise ConnectionError("a log file cannot be written to")

    async def close(self) -> None:
        return None


class LogSource(Source):
    """Replays a recorded log at real time or N× speed."""

    kind = "log"

    def __init__(
        self,
        name: str,
        role: Role | None,
        sink: Sink,
        *,
        path: str,
        speed: float = 1.0,
        loop: bool = False,
        allow_no_checksum: bool = False,
        **kw: Any,
    ) -> None:
        kw.setdefault("no_data_timeout_s", 0.0)
        super().__init__(name, role, sink, **kw)
        if not speed > 0:
            raise ValueError(f"speed {speed!r} must be > 0")
        self.path = Path(path)
        self.speed = speed
        self.loop = loop
        self.allow_no_checksum = allow_no_checksum
        self.played = 0
        self._health.detail.update({"path": str(path), "speed": speed, "loop": loop})

    async def _open(self) -> Link:
        if not self.path.is_file():
            raise FileNotFoundError(f"{self.path}: no such file")
        return _FileLink(self.path)

    async def _session(self, link: Link) -> None:
        while True:
            await self._play_once()
            if not self.loop:
                raise Finished(f"end of log ({self.played} records)")

    async def _play_once(self) -> None:
        loop = asyncio.get_running_loop()
        t0_log: float | None = None
        t0_wall = loop.time()
        h = self._health
        skipped: dict[str, int] = {}
        h.detail["skipped"] = skipped
        h.detail["lines"] = 0

        def counted() -> Iterator[str]:
            for text in _lines(self.path):
                h.detail["lines"] += 1
                yield text

        for rec in iter_log(counted(), skipped):
            if isinstance(rec, LogError):
                key = f"log.{rec.reason}"
                h.rejected[key] = h.rejected.get(key, 0) + 1
                why = SKIPPED_AS.get(rec.reason, rec.reason)
                skipped[why] = skipped.get(why, 0) + 1
                continue
            if self.role is not None and rec.channel != self.role:
                skipped["other_role"] = skipped.get("other_role", 0) + 1
                continue
            if t0_log is None or rec.new_base:
                t0_log, t0_wall = rec.t, loop.time()
            delay = t0_wall + (rec.t - t0_log) / self.speed - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
            self._got_data = True
            h.bytes_in += len(rec.sentence) + 1
            self._deliver(
                rec.sentence,
                parse(rec.sentence, allow_no_checksum=self.allow_no_checksum),
                role=rec.channel,
            )
            self.played += 1
            h.detail["line"] = rec.lineno
            if delay <= 0 and self.played % 256 == 0:
                await asyncio.sleep(0)  # far behind schedule: still let others run

    def _on_data(self, data: bytes, key: str) -> None:  # pragma: no cover - not stream based
        raise NotImplementedError


# ------------------------------------------------------------------------------------------------
# the kind


class LogSourceConfig(SourceBase):
    kind: Literal["log"]
    role: Role | None = None  # type: ignore[assignment]  # None: play every channel
    path: str = Field(min_length=1)
    speed: float = Field(1.0, gt=0, le=10000)
    loop: bool = False


def _from_config(cfg: LogSourceConfig, sink: Sink, overrides: Mapping[str, Any]) -> LogSource:
    return LogSource(
        cfg.name,
        cfg.role,
        sink,
        path=cfg.path,
        speed=cfg.speed,
        loop=cfg.loop,
        allow_no_checksum=cfg.allow_no_checksum,
        **overrides,
    )


DRIVER = Driver("log", LogSourceConfig, _from_config, writable=False)
