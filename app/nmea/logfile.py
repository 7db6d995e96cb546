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
``bad_channel`` (not compass/gps/acu), ``time_outlier`` (from :func:`iter_log` only: a t out of
step with the log's time base and not confirmed by the records after it, see :class:`TimeLine`;
the line is dropped, so one wild timestamp costs one line, not the rest of the log).

Every line is accounted for: :func:`iter_log` yields a record or an error for every line that
is not blank or a comment, in the order of the log, and counts those two in ``skipped``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from decimal import Decimal
from typing import Generic, Literal, TypeVar

Channel = Literal["compass", "gps", "acu"]
CHANNELS: tuple[Channel, ...] = ("compass", "gps", "acu")

# a LogError's reason as the counts of skipped lines name it (the replay JSON's ``skipped``, the
# log source's health); blank and comment lines are ``blank`` and ``comment``
SKIPPED_AS: dict[str, str] = {
    "format": "malformed",
    "bad_time": "bad_time",
    "bad_channel": "unknown_channel",
    "time_outlier": "time_outlier",
}

_T = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)")


@dataclass(frozen=True, slots=True)
class LogRecord:
    t: float
    channel: Channel
    sentence: str
    lineno: int = field(default=0, compare=False)  # 1-based line number from iter_log, else 0
    new_base: bool = field(default=False, compare=False)  # the first record of a new time base


@dataclass(frozen=True, slots=True)
class LogError:
    reason: str  # format | bad_time | bad_channel | time_outlier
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


def iter_log(
    lines: Iterable[str], skipped: dict[str, int] | None = None
) -> Iterator[LogRecord | LogError]:
    """Records and errors of a whole log, in the order of the log, with line numbers: one for
    every line that is not blank or a comment (those two are counted in ``skipped`` under
    ``blank`` / ``comment`` when it is given). A record out of step with the time base is held
    until the records after it decide (:class:`TimeLine`): it then comes out as a record, or as
    a ``time_outlier`` error (lines after it wait with it, at most ``CONFIRM_RECORDS``
    records)."""
    timeline: TimeLine[tuple[LogRecord, str]] = TimeLine()
    waiting: list[LogError] = []  # errors after a held record, out in line order with it
    for n, text in enumerate(lines, 1):
        r = parse_log_line(text)
        if r is None:
            if skipped is not None:
                key = "comment" if text.strip() else "blank"
                skipped[key] = skipped.get(key, 0) + 1
            continue
        if isinstance(r, LogError):
            err = LogError(r.reason, r.detail, r.text, n)
            if timeline.held:
                waiting.append(err)
            else:
                yield err
            continue
        rec = LogRecord(r.t, r.channel, r.sentence, n)
        yield from _decided(timeline, *timeline.offer(rec.t, (rec, text)), waiting)
    yield from _decided(timeline, *timeline.end(), waiting)


def _decided(
    timeline: TimeLine[tuple[LogRecord, str]],
    kept: list[tuple[LogRecord, str]],
    outliers: list[tuple[LogRecord, str]],
    waiting: list[LogError],
) -> Iterator[LogRecord | LogError]:
    out: list[LogRecord | LogError] = []
    for o, text in outliers:
        detail = f"t {o.t!r} is out of step with the log's time base and not confirmed"
        out.append(LogError("time_outlier", detail, text.rstrip(), o.lineno))
    for i, (k, _) in enumerate(kept):
        out.append(LogRecord(k.t, k.channel, k.sentence, k.lineno, timeline.rebased and i == 0))
    if timeline.held and not waiting:
        yield from out
        return
    if waiting:
        held_from = timeline.held[0][1][0].lineno if timeline.held else None
        ready = [e for e in waiting if held_from is None or e.lineno < held_from]
        waiting[:] = [e for e in waiting if held_from is not None and e.lineno > held_from]
        out.extend(ready)
        out.sort(key=lambda r: r.lineno)
    yield from out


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


# ---------------------------------------------------------------------------------------------
# the time base

MAX_STEP_S = 60.0  # a record more than this ahead of the time base (or behind it) is suspect
CONFIRM_RECORDS = 8  # records in step with a suspect one that make it the new time base

_Item = TypeVar("_Item")


class TimeLine(Generic[_Item]):
    """The running time base of a log, with the outlier rule (docs/nmea.md, "Recorded logs").

    The time base is the t of the last record kept. A record is *in step* when
    ``base <= t <= base + MAX_STEP_S``: it is kept and becomes the base. A record out of step
    (behind the base, or more than ``MAX_STEP_S`` ahead) is held as a candidate new base:

    - the next record in step with the *old* base makes every held record an outlier (dropped,
      counted ``time_outlier``): one wild timestamp costs one line, the log goes on;
    - a record in step with the last held one is held too; when ``CONFIRM_RECORDS`` records
      have confirmed the candidate, the time base moves there and every held record is kept
      (a log concatenated from two days, a recorder whose clock was set);
    - a record in step with neither makes the held ones outliers and is the new candidate;
    - at the end of the log, held records that were not confirmed are outliers.

    So records come out in their order in the log, each once, kept or an outlier; the kept ones
    are non-decreasing within one time base. :meth:`offer` takes one record, :meth:`end` the
    end of the log; both return ``(kept, outliers)``, the first kept record of a new base
    after which :attr:`rebased` says whether ``kept`` starts a new time base."""

    __slots__ = ("base", "confirm", "held", "max_step_s", "rebased")

    def __init__(self, max_step_s: float = MAX_STEP_S, confirm: int = CONFIRM_RECORDS) -> None:
        self.base: float | None = None
        self.held: list[tuple[float, _Item]] = []
        self.max_step_s = max_step_s
        self.confirm = confirm
        self.rebased = False

    def offer(self, t: float, item: _Item) -> tuple[list[_Item], list[_Item]]:
        self.rebased = False
        base = self.base
        if base is None:
            self.base = t
            return [item], []
        held = self.held
        if base <= t <= base + self.max_step_s:
            self.base = t
            if not held:
                return [item], []
            outliers = [i for _, i in held]
            held.clear()
            return [item], outliers
        if held:
            last = held[-1][0]
            if last <= t <= last + self.max_step_s:
                held.append((t, item))
                if len(held) <= self.confirm:
                    return [], []
                kept = [i for _, i in held]
                self.base = t
                held.clear()
                self.rebased = True
                return kept, []
            outliers = [i for _, i in held]
            held[:] = [(t, item)]
            return [], outliers
        held.append((t, item))
        return [], []

    def end(self) -> tuple[list[_Item], list[_Item]]:
        """The end of the log: held records were not confirmed, they are outliers."""
        self.rebased = False
        outliers = [i for _, i in self.held]
        self.held.clear()
        return [], outliers
