"""Replay a recorded log through the same wiring as ``satcompass serve``, as fast as possible.

``replay(lines)`` reads ``<t> <channel> <sentence>`` lines (DESIGN.md's recorded-log format),
parses each sentence and hands it to a :class:`app.runtime.Runtime` built under a simulated
clock: the engine, the deviation store and its refit, field work, and the outputs (sent to a
sink) are the runtime's own; only the clock, the timers and the store writer differ:

- the clock is the log's time: :class:`SimLoop` is a loop-like scheduler (``time``,
  ``call_later``, ``call_soon_threadsafe``) whose time moves to each record's t, running every
  timer due by then first (the engine's one-second tick, the output ticks, the refitted curve
  coming back from the writer) in time order; an output is ticked when its ``due_at`` comes
  (:meth:`SimLoop.watch_output`) rather than by a timer re-armed at every compass sample;
- the store writer runs each call at once (:class:`app.runtime.InlineWriter`), so a correction
  is a deviation sample and the curve is refit before the next record, as the writer thread
  does in serve a few milliseconds later;
- the store is a fresh SQLite file in a temporary directory, or a *copy* of ``db`` (an existing
  database: its deviation samples, settings and last correction, as serve would start from it).
  The database given is never written.

It returns a :class:`ReplayReport` whose :meth:`~ReplayReport.as_dict` is the JSON object
``satcompass replay LOG --json`` prints. No sleeping: a day of log replays in about 12 s of CPU.

Counting: every line of the input is counted once: ``lines`` = the records fed + every line
skipped, by reason in ``skipped`` (``blank``, ``comment``, ``malformed`` — not three fields —,
``bad_time``, ``unknown_channel``, ``time_outlier``: see :class:`app.nmea.logfile.TimeLine`).
``sentences`` is every line that is not blank or a comment; ``rejected`` is the skipped ones
that are not blank or a comment plus the sentences the codec rejected. A replay never ends
before its input does.

Plain records take a fast path (split, channel, plain decimal t, the time base in step); every
other line goes through :func:`app.nmea.logfile.parse_log_line` and the :class:`TimeLine`, so
both read a log as :func:`~app.nmea.logfile.iter_log` does. Compass sentences repeat a lot (a
parked vehicle's compass says the same few values), so their parse results are memoised; parse
results are immutable, so this changes nothing but the speed.

Why one file (for now): the simulated loop, the log reader, the sink and ``replay()`` are the one
thing ``satcompass replay`` is, and each exists only for it; ``bench/replay.py`` measures them
together. The simulated loop (``SimLoop``, ~100 lines) is the piece to move out when a second
caller needs one.
"""

from __future__ import annotations

import asyncio
import heapq
import math
import os
import re
import sqlite3
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, cast

from app.engine import (
    CorrectionApplied,
    CorrectionProposed,
    CorrectionRejected,
    EngineConfig,
    Event,
    HeadingOutput,
)
from app.engine.events import Approval
from app.geodesy import Method
from app.nmea.logfile import CHANNELS, SKIPPED_AS, LogError, TimeLine, parse_log_line
from app.nmea.parse import parse
from app.nmea.sentences import ParseResult
from app.outputs.transports import Transport
from app.satellites import DEFAULT_SATELLITE, Satellite

_MEMO_MAX = 4096  # distinct compass sentences remembered before the memo starts afresh
_CHANNELS = frozenset(CHANNELS)
# the log format's plain decimal t (as app.nmea.logfile reads it); a t this does not match is
# left to parse_log_line, so the codec has the last word on every unusual line
_PLAIN_T = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)")
# a time base that moves backwards (a confirmed one, TimeLine) continues this long after the
# last record, so the pipeline's time never goes back
REBASE_GAP_S = 60.0
# log time without a record longer than this: the timers due in it fire once at its end
# (engine ticks over a silence only re-evaluate ages; a day's gap must not cost 86,400 ticks)
MAX_IDLE_S = 30.0
SINK_OUTPUT = "replay-sink"


# --------------------------------------------------------------------------------------------
# the simulated clock


class _Timer:
    __slots__ = ("args", "callback", "cancelled", "when")

    def __init__(self, when: float, callback: Callable[..., object], args: tuple[Any, ...]):
        self.when = when
        self.callback = callback
        self.args = args
        self.cancelled = False

    def cancel(self) -> None:
        self.cancelled = True


class _Due(Protocol):
    due_at: float  # app.outputs.Output's: when its tick next has something to do


class _Watch:
    """An output the loop watches: ``callback(output)`` at ``output.due_at`` (a nanosecond
    past) plus ``slack``, not before the time it was armed at (as a timer armed then would)."""

    __slots__ = ("armed_t", "callback", "forced", "slack")

    def __init__(self, callback: Callable[[Any], object], armed_t: float, slack: float) -> None:
        self.callback = callback
        self.armed_t = armed_t
        self.slack = slack
        self.forced: float | None = None  # the end of a silence (see SimLoop.advance)


class SimLoop:
    """The part of an event loop the runtime's timers use, on a simulated clock that only
    :meth:`advance` moves. Callbacks run in time order (then in the order they were made).

    Outputs are not re-armed timers here: an output's due time moves later with every heading
    it sends (a timer would fire once per sample to find nothing to do), so the loop reads
    ``due_at`` whenever it looks for what is due (:meth:`watch_output`)."""

    def __init__(self, t0: float) -> None:
        self.now = t0
        self._heap: list[tuple[float, int, _Timer]] = []
        self._seq = 0
        self.watched: dict[Any, _Watch] = {}  # output -> its watch, while armed

    def watch_output(self, output: _Due, callback: Callable[[Any], object], slack: float) -> None:
        """Arm ``output``: ``callback(output)`` once when it is due (re-armed by the callback,
        as a timer would be). Arming again moves the earliest time to now."""
        self.watched[output] = _Watch(callback, self.now, slack)

    def _watch_when(self, output: _Due, w: _Watch) -> float:
        if w.forced is not None:
            return w.forced
        a = w.armed_t  # the arithmetic of a timer armed at a: a + next_tick_in() + slack
        return a + (max(0.0, output.due_at + 1e-9 - a) + w.slack)

    def _next_watch(self) -> tuple[float, Any]:
        when, first = math.inf, None
        for o, w in self.watched.items():
            at = self._watch_when(o, w)
            if at < when:
                when, first = at, o
        return when, first

    def time(self) -> float:
        return self.now

    def call_later(self, delay: float, callback: Callable[..., object], *args: Any) -> _Timer:
        # call_at inlined: an output re-arms its timer once per compass sample
        when = self.now + delay if delay > 0.0 else self.now
        timer = _Timer(when, callback, args)
        self._seq += 1
        heapq.heappush(self._heap, (when, self._seq, timer))
        return timer

    def call_at(self, when: float, callback: Callable[..., object], *args: Any) -> _Timer:
        timer = _Timer(when, callback, args)
        self._seq += 1
        heapq.heappush(self._heap, (when, self._seq, timer))
        return timer

    def call_soon(self, callback: Callable[..., object], *args: Any) -> _Timer:
        return self.call_at(self.now, callback, *args)

    call_soon_threadsafe = call_soon

    def advance(self, t: float) -> None:
        """Run every timer due by ``t`` (each at its time), then stand at ``t``. Across more
        than MAX_IDLE_S without a call, the timers due in the silence fire once at its end."""
        heap = self._heap
        if t - self.now > MAX_IDLE_S:
            self._run_until(self.now + MAX_IDLE_S)
            skip_to = t - 1.0
            moved = []
            while heap and heap[0][0] < skip_to:
                moved.append(heapq.heappop(heap))
            for _, seq, timer in moved:
                timer.when = skip_to
                heapq.heappush(heap, (skip_to, seq, timer))
            for o, w in self.watched.items():
                if self._watch_when(o, w) < skip_to:
                    w.forced = skip_to
        self._run_until(t)

    def _run_until(self, t: float) -> None:
        heap = self._heap
        pop = heapq.heappop
        watched = self.watched
        while True:
            w_when, w_out = self._next_watch() if watched else (math.inf, None)
            if heap and heap[0][0] <= t and heap[0][0] <= w_when:
                when, _, timer = pop(heap)
                if timer.cancelled:
                    continue
                if when > self.now:
                    self.now = when
                timer.callback(*timer.args)
            elif w_when <= t:
                w = watched.pop(w_out)  # fired: gone unless the callback arms it again
                if w_when > self.now:
                    self.now = w_when
                w.callback(w_out)
            else:
                break
        if t > self.now:
            self.now = t


# --------------------------------------------------------------------------------------------
# the report


@dataclass
class ReplayReport:
    sentences: int = 0
    rejected: int = 0
    elapsed_s: float = 0.0
    corrections: list[dict[str, Any]] = field(default_factory=list)
    final: dict[str, Any] = field(default_factory=dict)
    lines: int = 0
    skipped: dict[str, int] = field(default_factory=dict)
    outputs: dict[str, Any] = field(default_factory=dict)  # not in the JSON contract
    deviation: Mapping[str, Any] = field(default_factory=dict)  # not in the JSON contract
    # CPU seconds (time.process_time) of the parts: start, records (first to last), stop
    timings: dict[str, float] = field(default_factory=dict)  # not in the JSON contract

    @property
    def rate_per_s(self) -> float:
        return self.sentences / self.elapsed_s if self.elapsed_s > 0.0 else 0.0

    @property
    def log_errors(self) -> dict[str, int]:
        """The skipped lines that are not blank or a comment."""
        return {k: v for k, v in self.skipped.items() if k not in ("blank", "comment")}

    def as_dict(self) -> dict[str, Any]:
        """The ``satcompass replay --json`` object: the keys DESIGN.md fixes, then the added
        ``lines`` and ``skipped``."""
        return {
            "sentences": self.sentences,
            "rejected": self.rejected,
            "elapsed_s": self.elapsed_s,
            "rate_per_s": self.rate_per_s,
            "corrections": self.corrections,
            "final": self.final,
            "lines": self.lines,
            "skipped": dict(self.skipped),
        }

    def summary(self) -> str:
        """One line for stderr: how many lines were read and what was skipped, by reason."""
        what = ", ".join(f"{k} {v}" for k, v in sorted(self.skipped.items())) or "none"
        return f"satcompass replay: {self.lines} lines read, {self.sentences} sentences; skipped: {what}"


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


# --------------------------------------------------------------------------------------------
# reading the log


@dataclass
class _Reader:
    """The log's records, every other line counted in ``skipped``: the fast path for plain
    records, parse_log_line and the TimeLine for the rest (as iter_log reads a log)."""

    skipped: dict[str, int]
    lines: int = 0
    sentences: int = 0

    def records(self, lines: Iterable[str]) -> Iterator[tuple[float, str, str, bool]]:
        """(t, channel, sentence, new time base) of every record kept, in order."""
        skipped = self.skipped
        channels = _CHANNELS
        plain_t = _PLAIN_T.fullmatch
        timeline: TimeLine[tuple[float, str, str]] = TimeLine()
        step = timeline.max_step_s
        base = -math.inf  # timeline.base while nothing is held, else -inf (the slow path)
        n = 0
        nonblank = 0
        try:
            for text in lines:
                n += 1
                parts = text.split(None, 2)
                if len(parts) == 3:
                    ch = parts[1]
                    ts = parts[0]
                    # digits with at most one dot (str.isdecimal is re's \d), else the pattern
                    if ch in channels and (
                        ts.replace(".", "", 1).isdecimal() or plain_t(ts) is not None
                    ):
                        t = float(ts)
                        if base <= t <= base + step:  # in step, nothing held: kept at once
                            base = timeline.base = t
                            nonblank += 1
                            yield t, ch, parts[2].rstrip(), False
                            continue
                rec = parse_log_line(text)
                if rec is None:
                    key = "comment" if parts else "blank"
                    skipped[key] = skipped.get(key, 0) + 1
                    continue
                nonblank += 1
                if isinstance(rec, LogError):
                    key = SKIPPED_AS.get(rec.reason, rec.reason)
                    skipped[key] = skipped.get(key, 0) + 1
                    continue
                kept, outliers = timeline.offer(rec.t, (rec.t, rec.channel, rec.sentence))
                if outliers:
                    skipped["time_outlier"] = skipped.get("time_outlier", 0) + len(outliers)
                rebased = timeline.rebased
                for i, (kt, kch, ks) in enumerate(kept):
                    yield kt, kch, ks, rebased and i == 0
                assert timeline.base is not None
                base = -math.inf if timeline.held else timeline.base
            _, outliers = timeline.end()
            if outliers:
                skipped["time_outlier"] = skipped.get("time_outlier", 0) + len(outliers)
        finally:
            self.lines = n
            self.sentences = nonblank


# --------------------------------------------------------------------------------------------
# the pipeline


def _engine_table(config: EngineConfig | Mapping[str, Any] | None) -> dict[str, Any]:
    if config is None:
        return {}
    if isinstance(config, EngineConfig):
        return dict(config.as_dict())
    return dict(config)


class DatabaseUnreadable(ValueError):
    """``--db`` names no file, or one that is not an SQLite database."""


def _copy_db(src: str, dst: Path) -> None:
    """A consistent copy of an existing database (SQLite's online backup), read-only on src."""
    if not Path(src).is_file():
        raise DatabaseUnreadable(f"{src}: no such database")
    try:
        with (
            sqlite3.connect(f"file:{Path(src).resolve()}?mode=ro", uri=True) as s,
            sqlite3.connect(dst) as d,
        ):
            s.backup(d)
    except sqlite3.Error as e:
        raise DatabaseUnreadable(f"{src}: not a satcompass database ({e})") from None


class _Sink(Transport):
    """Where the replay's output sends: bytes and sentences counted, nothing kept."""

    def __init__(self, description: str = "replay sink") -> None:
        self.bytes = 0
        self.sentences = 0
        self.description = description

    def send(self, data: bytes) -> None:
        self.bytes += len(data)
        self.sentences += data.count(b"\n")

    def describe(self) -> str:
        return self.description


def replay(
    lines: Iterable[str],
    *,
    config: EngineConfig | Mapping[str, Any] | None = None,
    satellite: Satellite = DEFAULT_SATELLITE,
    method: Method = "look",
    approval: Approval = "auto",
    on_event: Callable[[Event], None] | None = None,
    db: str | None = None,
) -> ReplayReport:
    """Run the log through the serve wiring under the log's clock and report. ``on_event``
    sees every event the runtime handles, heading outputs included. ``db``: start from a copy
    of this database instead of an empty one (:class:`DatabaseUnreadable` if it cannot be
    read)."""
    from app.runtime import InlineWriter, Runtime
    from app.store import StoreError

    report = ReplayReport()
    reader = _Reader(report.skipped)
    records = reader.records(lines)
    start = time.perf_counter()
    first = next(records, None)
    with tempfile.TemporaryDirectory(prefix="satcompass-replay-", dir=_scratch_dir()) as tmp:
        db_path = Path(tmp) / "replay.db"
        if db is not None:
            _copy_db(db, db_path)
        cfg = _config(config, satellite, method, approval, db_path)
        sink = _Sink(f"replay sink ({SINK_OUTPUT})")  # the one output's (_config)
        loop = SimLoop(first[0] if first is not None else 0.0)
        rt = Runtime(
            cfg,
            db_path=str(db_path),
            env={"SATCOMPASS_ADMIN_PASSWORD": "replay-has-no-users-Q7"},
            scheduler=cast(asyncio.AbstractEventLoop, loop),
            writer=InlineWriter(),
            output_transport=lambda oc: sink,
        )
        corrections = report.corrections
        rejected = [0]

        def on_other(ev: Event) -> None:
            entry = correction_entry(ev)
            if entry is not None:
                corrections.append(entry)
            if on_event is not None:
                on_event(ev)

        rt.event_listeners.append(on_other)
        if on_event is not None:
            rt.heading_listeners.append(cast(Callable[[HeadingOutput], None], on_event))

        timings = report.timings

        async def run() -> None:
            c0 = time.process_time()
            try:
                await rt.start()
            except StoreError as e:  # e.g. a database newer than this program
                await rt.stop()
                why = str(e).replace(f"database {db_path} ", "it ")  # the copy is ours
                raise DatabaseUnreadable(f"{db}: {why}") from None
            c1 = time.process_time()
            timings["start_s"] = c1 - c0
            try:
                last_t = _drive(rt, loop, first, records) if first is not None else 0.0
                timings["records_s"] = time.process_time() - c1
                report.deviation = rt.deviation()
                report.outputs = {o.name: o.health_dict() for o in rt.outputs}
                report.final = _final(rt, last_t)
                rejected[0] = rt.engine.snapshot().counts["rejected"]
            finally:
                c2 = time.process_time()
                await rt.stop()
                timings["stop_s"] = time.process_time() - c2

        asyncio.run(run())
    report.elapsed_s = time.perf_counter() - start
    report.lines = reader.lines
    report.sentences = reader.sentences
    errors = sum(report.log_errors.values())
    report.rejected = errors + rejected[0]
    report.outputs["sink"] = {"bytes": sink.bytes, "sentences": sink.sentences}
    return report


def _config(
    engine: EngineConfig | Mapping[str, Any] | None,
    satellite: Satellite,
    method: Method,
    approval: Approval,
    db_path: Path,
) -> Any:
    """The runtime's configuration: the options and the [engine] table, nothing else. Built
    without the environment (``Config()`` reads ``SATCOMPASS_*``: a shelter's environment must
    not give the replay sources, an MQTT publisher, or override its options); no sources; one
    output (HDT + THS at 10 Hz), sent to the sink."""
    from app.config import Config, OutputConfig, SatelliteConfig, StoreConfig

    table = _engine_table(engine)
    EngineConfig.from_mapping(table)  # checked here (ValueError), as the runtime will read it
    name = satellite.name if satellite.name in _catalog_names() else repr(satellite.lon_deg)
    return Config.model_construct(
        engine=table,
        satellite=SatelliteConfig(name=name),
        method=method,
        approval=approval,
        store=StoreConfig(db=str(db_path)),
        sources=[],
        outputs=[  # the transport is the sink (Runtime's output_transport): these are unused
            OutputConfig.model_validate(
                {"name": SINK_OUTPUT, "kind": "udp", "host": "127.0.0.1", "port": 9}
            )
        ],
    )


def _scratch_dir() -> str | None:
    """Where the replay's store lives: memory-backed when the system has it (/dev/shm: the store
    is scratch, and a disk's syncs would cost more than the replay), else the temporary dir."""
    shm = Path("/dev/shm")
    return str(shm) if shm.is_dir() and os.access(shm, os.W_OK) else None


def _catalog_names() -> set[str]:
    from app import satellites

    return {s.name for s in satellites.CATALOG}


def _drive(
    rt: Any,
    loop: SimLoop,
    first: tuple[float, str, str, bool],
    records: Iterator[tuple[float, str, str, bool]],
) -> float:
    """Feed every record at its time (the timers due before it first); the last one's t."""
    from app.runtime import OUTPUT_TIMER_SLACK_S

    memo: dict[str, ParseResult] = {}
    feed = rt.feed_at
    advance = loop.advance
    heap = loop._heap
    # the one output the replay has (_config), watched: its tick may be due when its due_at
    # (+ 1 ns + the slack, at least) has passed; advance() then looks precisely
    (out,) = rt.outputs
    early = OUTPUT_TIMER_SLACK_S / 2.0
    offset = 0.0
    last = -math.inf
    for t, channel, line, new_base in _chain(first, records):
        if new_base and t + offset < last:  # a confirmed time base behind: continue after
            offset = last + REBASE_GAP_S - t
        t += offset
        if t > last:
            last = t
        if (heap and heap[0][0] <= t) or out.due_at + early <= t or t - loop.now > MAX_IDLE_S:
            advance(t)
        else:
            loop.now = t
        if channel == "compass":
            result = memo.get(line)
            if result is None:
                result = parse(line)
                if len(memo) >= _MEMO_MAX:
                    memo.clear()
                memo[line] = result
        else:
            result = parse(line)
        feed(t, channel, result, line)
    advance(last)
    if rt._tick_timer is not None:  # the last tick is now, at the end of the log
        rt._tick_timer.cancel()
    rt._tick()
    return last


def _chain(
    first: tuple[float, str, str, bool], rest: Iterator[tuple[float, str, str, bool]]
) -> Iterator[tuple[float, str, str, bool]]:
    yield first
    yield from rest


def _final(rt: Any, last_t: float) -> dict[str, Any]:
    snap = rt.engine.snapshot()
    return {
        "t": last_t,
        "heading_raw_deg": snap.heading_raw_deg,
        "heading_deg": snap.heading_deg,
        "correction_deg": snap.correction_deg,
        "mode": snap.mode,
        "state": snap.step,
        "reason": snap.reason,  # added: why the mode is what it is (docs/engine.md)
    }


def print_summary(report: ReplayReport) -> None:
    print(report.summary(), file=sys.stderr)


def load_config(path: str) -> EngineConfig:
    """EngineConfig from the ``[engine]`` table of a TOML file (other tables are ignored).
    ValueError with a one-line message for an unreadable file, bad TOML, an unknown key or a
    bad value."""
    return EngineConfig.from_mapping(load_engine_table(path))


def load_engine_table(path: str) -> dict[str, Any]:
    """The ``[engine]`` table of a TOML file, checked as :func:`load_config` checks it."""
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
        EngineConfig.from_mapping(table)
    except (TypeError, ValueError) as e:
        raise ValueError(f"config {path}: [engine] {e}") from None
    return dict(table)
