"""Replay a recorded log through the codec and the engine, as fast as possible.

``replay(lines)`` reads ``<t> <channel> <sentence>`` lines (DESIGN.md's recorded-log format),
parses each sentence, feeds the engine, ticks its clock once per second of log time, and
returns a :class:`ReplayReport` whose :meth:`~ReplayReport.as_dict` is exactly the JSON object
``satcompass replay LOG --json`` prints. No sleeping: a day of log replays in seconds.

Counting: ``sentences`` is every log line that is not blank or a comment (a record or a
malformed log line); ``rejected`` is the malformed log lines (``parse_log_line``'s errors, and
records whose t goes backwards, dropped as ``iter_log`` does) plus the sentences the codec
rejected. Plain records take a fast path (split, channel, plain decimal t); every other line
goes through :func:`app.nmea.logfile.parse_log_line`, so both read a log the same way. Compass sentences repeat a lot (a parked vehicle's compass says the same few
values), so their parse results are memoised; parse results are immutable, so this changes
nothing but the speed.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from itertools import islice
from typing import Any

from app.engine import (
    CorrectionApplied,
    CorrectionProposed,
    CorrectionRejected,
    Engine,
    EngineConfig,
    Event,
    HeadingOutput,
)
from app.engine.events import Approval
from app.geodesy import Method
from app.nmea.logfile import CHANNELS, LogError, parse_log_line
from app.nmea.parse import parse
from app.nmea.sentences import ParseResult
from app.satellites import DEFAULT_SATELLITE, Satellite

_MEMO_MAX = 4096  # distinct compass sentences remembered before the memo starts afresh
_TICK_S = 1.0
_CHUNK = 256  # lines read and parsed before they are fed
_CHANNELS = frozenset(CHANNELS)
# the log format's plain decimal t (as app.nmea.logfile reads it); a t this does not match is
# left to parse_log_line, so the codec has the last word on every unusual line
_PLAIN_T = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)")


@dataclass
class ReplayReport:
    sentences: int = 0
    rejected: int = 0
    elapsed_s: float = 0.0
    corrections: list[dict[str, Any]] = field(default_factory=list)
    final: dict[str, Any] = field(default_factory=dict)
    log_errors: dict[str, int] = field(default_factory=dict)  # not in the JSON contract

    @property
    def rate_per_s(self) -> float:
        return self.sentences / self.elapsed_s if self.elapsed_s > 0.0 else 0.0

    def as_dict(self) -> dict[str, Any]:
        """The ``satcompass replay --json`` object, keys as DESIGN.md fixes them."""
        return {
            "sentences": self.sentences,
            "rejected": self.rejected,
            "elapsed_s": self.elapsed_s,
            "rate_per_s": self.rate_per_s,
            "corrections": self.corrections,
            "final": self.final,
        }


def correction_entry(ev: Event) -> dict[str, Any] | None:
    """One ``corrections`` entry for a proposed / applied / rejected event, else None."""
    if isinstance(ev, CorrectionApplied):
        status, reason = "applied", ev.reason
    elif isinstance(ev, CorrectionProposed):
        status, reason = "proposed", ev.reason
    elif isinstance(ev, CorrectionRejected):
        status, reason = "rejected", ev.reason
    else:
        return None
    inputs = ev.inputs
    return {
        "t": ev.t,
        "value_deg": ev.value_deg,
        "status": status,
        "reason": reason,
        "ref_az_deg": inputs.ref_az_deg if inputs is not None else None,
        "pointing_az_deg": inputs.pointing_az_deg if inputs is not None else None,
        "compass_deg": inputs.compass_deg if inputs is not None else None,
        "lat": inputs.lat if inputs is not None else None,
        "lon": inputs.lon if inputs is not None else None,
    }


def replay(
    lines: Iterable[str],
    *,
    config: EngineConfig | None = None,
    satellite: Satellite = DEFAULT_SATELLITE,
    method: Method = "look",
    approval: Approval = "auto",
    on_event: Callable[[Event], None] | None = None,
    engine: Engine | None = None,
) -> ReplayReport:
    """Run the log through a fresh engine (or the one given) and report. ``on_event`` sees
    every event, heading outputs included; without it the engine skips building those."""
    eng = (
        engine
        if engine is not None
        else Engine(config, satellite, method, approval, emit_headings=on_event is not None)
    )
    report = ReplayReport()
    corrections = report.corrections
    log_errors = report.log_errors
    memo: dict[str, ParseResult] = {}
    feed = eng.feed
    channels = _CHANNELS
    plain_t = _PLAIN_T.fullmatch
    next_tick = -math.inf
    last_t: float | None = None  # of the last record kept
    n = 0
    rejected = 0
    chunk: list[tuple[float, str, ParseResult]] = []
    it = iter(lines)
    start = time.perf_counter()
    while True:
        # Phase 1: read and parse a chunk of lines. Phase 2: feed it to the engine. Running
        # each phase over a chunk keeps each one's code hot (interleaving them line by line
        # costs about a fifth more), with memory bounded by the chunk.
        chunk.clear()
        for text in islice(it, _CHUNK):
            parts = text.rstrip().split(None, 2)
            plain = False
            if len(parts) == 3 and parts[1] in channels:
                ts = parts[0]
                # digits with at most one dot (str.isdecimal is re's \d), else the full pattern
                if ts.replace(".", "", 1).isdecimal() or plain_t(ts) is not None:
                    t = float(ts)
                    plain = math.isfinite(t)
            if plain:
                channel, line = parts[1], parts[2]
            else:  # anything but a plain record is read by the codec's parse_log_line
                rec = parse_log_line(text)
                if rec is None:
                    continue
                if isinstance(rec, LogError):
                    n += 1
                    rejected += 1
                    log_errors[rec.reason] = log_errors.get(rec.reason, 0) + 1
                    continue
                t, channel, line = rec.t, rec.channel, rec.sentence
            n += 1
            if last_t is not None and t < last_t:  # as iter_log: the line is dropped
                rejected += 1
                log_errors["t_decreasing"] = log_errors.get("t_decreasing", 0) + 1
                continue
            last_t = t
            if channel == "compass":
                result = memo.get(line)
                if result is None:
                    result = parse(line)
                    if len(memo) >= _MEMO_MAX:
                        memo.clear()
                    memo[line] = result
            else:
                result = parse(line)
            chunk.append((t, channel, result))
        if not chunk:
            break
        for t, channel, result in chunk:
            if t >= next_tick:
                if next_tick != -math.inf:
                    _handle(eng.tick(t), corrections, on_event)
                next_tick = t + _TICK_S
            events = feed(t, channel, result)  # type: ignore[arg-type]
            if events:
                if on_event is not None:
                    for ev in events:
                        on_event(ev)
                if len(events) > 1 or type(events[0]) is not HeadingOutput:
                    _handle(events, corrections, None)
    if last_t is not None:
        _handle(eng.tick(last_t), corrections, on_event)
    report.elapsed_s = time.perf_counter() - start
    report.sentences = n
    snap = eng.snapshot()
    report.rejected = rejected + snap.counts["rejected"]
    report.final = {
        "t": last_t if last_t is not None else 0.0,
        "heading_raw_deg": snap.heading_raw_deg,
        "heading_deg": snap.heading_deg,
        "correction_deg": snap.correction_deg,
        "mode": snap.mode,
        "state": snap.step,
        "reason": snap.reason,  # added: why the mode is what it is (docs/engine.md)
    }
    return report


def _handle(
    events: list[Event],
    corrections: list[dict[str, Any]],
    on_event: Callable[[Event], None] | None,
) -> None:
    for ev in events:
        if on_event is not None:
            on_event(ev)
        entry = correction_entry(ev)
        if entry is not None:
            corrections.append(entry)


def load_config(path: str) -> EngineConfig:
    """EngineConfig from the ``[engine]`` table of a TOML file (other tables are ignored).
    ValueError with a one-line message for an unreadable file, bad TOML, an unknown key or a
    bad value."""
    import tomllib

    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except OSError as e:
        raise ValueError(f"config {path}: {e.strerror or e}") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"config {path}: not valid TOML: {e}") from None
    table = data.get("engine", {})
    if not isinstance(table, dict):
        raise ValueError(f"config {path}: [engine] must be a table")
    try:
        return EngineConfig.from_mapping(table)
    except (TypeError, ValueError) as e:
        raise ValueError(f"config {path}: [engine] {e}") from None
