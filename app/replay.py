"""Replay a recorded log through the codec and the engine, as fast as possible.

``replay(lines)`` reads ``<t> <channel> <sentence>`` lines (DESIGN.md's recorded-log format),
parses each sentence, feeds the engine, ticks its clock once per second of log time, and
returns a :class:`ReplayReport` whose :meth:`~ReplayReport.as_dict` is exactly the JSON object
``satcompass replay LOG --json`` prints. No sleeping: a day of log replays in seconds.

Counting: ``sentences`` is every log line that is not blank or a comment (a record or a
malformed log line); ``rejected`` is the malformed log lines plus the sentences the codec
rejected. Compass sentences repeat a lot (a parked vehicle's compass says the same few
values), so their parse results are memoised; parse results are immutable, so this changes
nothing but the speed.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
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
from app.nmea.logfile import LogError, iter_log
from app.nmea.parse import parse
from app.nmea.sentences import ParseResult
from app.satellites import DEFAULT_SATELLITE, Satellite

_MEMO_MAX = 4096  # distinct compass sentences remembered before the memo starts afresh
_TICK_S = 1.0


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
    """Run the log through a fresh engine (or the one given) and report."""
    eng = engine if engine is not None else Engine(config, satellite, method, approval)
    report = ReplayReport()
    corrections = report.corrections
    memo: dict[str, ParseResult] = {}
    feed = eng.feed
    next_tick: float | None = None
    last_t = 0.0
    n = 0
    rejected = 0
    start = time.perf_counter()
    for rec in iter_log(lines):
        n += 1
        if isinstance(rec, LogError):
            rejected += 1
            report.log_errors[rec.reason] = report.log_errors.get(rec.reason, 0) + 1
            continue
        t = rec.t
        channel = rec.channel
        line = rec.sentence
        if channel == "compass":
            result = memo.get(line)
            if result is None:
                result = parse(line)
                if len(memo) >= _MEMO_MAX:
                    memo.clear()
                memo[line] = result
        else:
            result = parse(line)
        if next_tick is None:
            next_tick = t + _TICK_S
        elif t >= next_tick:
            _handle(eng.tick(t), corrections, on_event)
            next_tick = t + _TICK_S
        events = feed(t, channel, result)
        last_t = t
        if on_event is not None:
            for ev in events:
                on_event(ev)
        if len(events) > 1 or (events and type(events[0]) is not HeadingOutput):
            _handle(events, corrections, None)
    if n:
        _handle(eng.tick(last_t), corrections, on_event)
    report.elapsed_s = time.perf_counter() - start
    report.sentences = n
    snap = eng.snapshot()
    report.rejected = rejected + snap.counts["rejected"]
    report.final = {
        "t": last_t,
        "heading_raw_deg": snap.heading_raw_deg,
        "heading_deg": snap.heading_deg,
        "correction_deg": snap.correction_deg,
        "mode": snap.mode,
        "state": snap.step,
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
