"""``satcompass record``: what the configured sources receive, written as a recorded log.

Every framed line (accepted or not: a log keeps the garbage a device sent) becomes one
``<t> <channel> <sentence>`` line, flushed as it comes, so a recording cut short by a crash or
a power cut loses at most the line being written. ``t`` is the wall-clock receive time, held
non-decreasing (a clock step back repeats the last t instead of breaking the log).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import signal
import sys
import time
from collections import Counter
from typing import TextIO

from app.config import Config
from app.devices.base import Received
from app.devices.factory import Sources
from app.nmea.logfile import format_log_line


class LogWriter:
    """A sink that appends received lines to an open text file."""

    def __init__(self, out: TextIO) -> None:
        self.out = out
        self.written: Counter[str] = Counter()
        self.skipped = 0
        self._last_t = -math.inf

    def __call__(self, r: Received) -> None:
        t = max(r.t_received, self._last_t)
        try:
            line = format_log_line(t, r.role, r.raw_line)
        except ValueError:  # e.g. trailing spaces: it would not read back as the same line
            self.skipped += 1
            return
        self._last_t = t
        self.out.write(line + "\n")
        self.out.flush()
        self.written[r.source_name] += 1


async def record(cfg: Config, out: TextIO, duration_s: float | None) -> LogWriter:
    """Run the configured sources into ``out`` until ``duration_s`` passes or SIGINT/SIGTERM."""
    writer = LogWriter(out)
    out.write(f"# satcompass record, started {time.strftime('%Y-%m-%dT%H:%M:%S%z')}\n")
    out.flush()
    sources = Sources.from_config(cfg.sources, writer)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    installed = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
            installed.append(sig)
    try:
        sources.start()
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(duration_s):
                await stop.wait()
    finally:
        await sources.stop()
        for sig in installed:
            loop.remove_signal_handler(sig)
    for s in sources:
        h = s.health()
        if h["last_error"] and not writer.written[s.name]:
            print(
                f"satcompass record: {s.name}: nothing received ({h['last_error']})",
                file=sys.stderr,
            )
    return writer
