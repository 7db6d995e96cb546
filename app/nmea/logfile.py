"""The recorded-log format (input of ``satcompass replay``, output of ``satcompass record``).

One sentence per line, as DESIGN.md fixes it::

    <t> <channel> <sentence>

- ``t``: seconds as a plain decimal number (UNIX time or any monotonic origin), non-decreasing;
- ``channel``: ``compass``, ``gps`` or ``acu`` (the role of the source it came from);
- ``sentence``: the raw NMEA line as received, without CR LF (it may hold spaces, e.g. TXT);
- blank lines and lines starting with ``#`` are ignored; a malformed line is a :class:`LogError`,
  counted by the caller, never fatal.

Fields are separated by runs of spaces or tabs; trailing whitespace (and CR LF) is ignored. The
sentence is *not* checked here: that is :func:`app.nmea.parse.parse`'s job, so a log can carry
the garbage a real device sent. Pure: callers open the files and pass the lines in.

LogError reasons: ``format`` (not three fields), ``bad_time`` (t not a plain finite decimal),
``bad_channel`` (not compass/gps/acu), ``t_decreasing`` (t below the previous record's; from
:func:`iter_log` only — the line is dropped and later lines are compared with the last *kept* t,
so one bad timestamp costs one line, not the rest of the log).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from decimal import Decimal
from typing import Literal

Channel = Literal["compass", "gps", "acu"]
CHANNELS: tuple[Channel, ...] = ("compass", "gps", "acu")

_T = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)")


@dataclass(frozen=True, slots=True)
class LogRecord:
    t: float
    channel: Channel
    sentence: str
    lineno: int = field(default=0, compare=False)  # 1-based line number from iter_log, else 0


@dataclass(frozen=True, slots=True)
class LogError:
    reason: str  # format | bad_time | bad_channel | t_decreasing
    detail: str
    text: str  # the offending line, without its line end
    lineno: int = field(default=0, compare=False)


def parse_log_line(text: str) -> LogRecord | LogError | None:
    """One log line -> a record, an error, or None for a blank or ``#`` comment line."""
    line = text.rstrip()
    parts = line.split(None, 2)
    if not parts or parts[0][0] == "#":
        return None
    if len(parts) < 3:
        return LogError("format", "expected '<t> <channel> <sentence>'", line)
    ts, channel, sentence = parts
    t = float(ts) if _T.fullmatch(ts) else math.nan
    if not math.isfinite(t):
        return LogError("bad_time", f"t {ts[:40]!r} is not a finite decimal number", line)
    if channel not in CHANNELS:
        return LogError("bad_channel", f"channel {channel!r} is not compass, gps or acu", line)
    return LogRecord(t, channel, sentence)


def iter_log(lines: Iterable[str]) -> Iterator[LogRecord | LogError]:
    """Records and errors of a whole log, in order, with line numbers; blank/comment lines are
    skipped. A record whose t is below the previous kept record's becomes a ``t_decreasing``
    error."""
    last: float | None = None
    for n, text in enumerate(lines, 1):
        r = parse_log_line(text)
        if r is None:
            continue
        if isinstance(r, LogError):
            yield LogError(r.reason, r.detail, r.text, n)
            continue
        if last is not None and r.t < last:
            yield LogError(
                "t_decreasing", f"t {r.t!r} is below the previous {last!r}", text.rstrip(), n
            )
            continue
        last = r.t
        yield LogRecord(r.t, r.channel, r.sentence, n)


def format_log_line(t: float, channel: Channel, sentence: str) -> str:
    """One log line (without a line end). ``t`` is written as the shortest plain decimal that
    reads back as the same float, so ``parse_log_line(format_log_line(t, c, s))`` gives back
    exactly ``t``. Raises ValueError for a non-finite t, an unknown channel, or a sentence
    holding a line end or surrounding whitespace (it would not read back)."""
    if not math.isfinite(t):
        raise ValueError(f"t {t!r} is not finite")
    if channel not in CHANNELS:
        raise ValueError(f"channel {channel!r} is not one of {', '.join(CHANNELS)}")
    if not sentence or sentence != sentence.strip() or "\n" in sentence or "\r" in sentence:
        raise ValueError(f"sentence {sentence!r} is empty or would not read back")
    ts = repr(float(t))
    if "e" in ts:
        ts = format(Decimal(ts), "f")
    return f"{ts} {channel} {sentence}"
