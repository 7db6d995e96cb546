"""The one place that wires things: sources -> engine -> store, outputs and live broadcast.

Theory of operation
-------------------
Everything runs on one asyncio event loop, and nothing on the heading path ever waits:

* **In.** Each device source (app/devices) calls :meth:`Runtime._on_received` for every line it
  frames, on the loop. The line goes straight into the engine (sans-I/O, microseconds), so a
  compass sentence becomes a corrected heading with no queue hop.
* **Out.** The engine's events are handled at once: a heading goes to every output consumer
  (non-blocking sends; app/outputs) and to the broadcast hub (coalesced per client;
  app/broadcast); proposals, corrections, alarms and operator actions are queued for the store.
* **Store.** One writer thread owns the SQLite connection's writes (:class:`_Writer`); the loop
  hands it work and never waits for it — except an operator's action, whose HTTP answer waits
  until the action is durably committed (that is what "acknowledged" means). A failing store
  (locked, full, read-only) is counted, reported in /status and /readyz, and never stops the
  heading output. An action's record and the state change it makes (the override's row, the
  proposal it accepts, the alarm it acknowledges) commit in one transaction, or neither does.
* **Restart.** At start the engine gets back what the store says was in force: the correction
  by the audit trail (``Store.correction_in_force``: the last acknowledged action wins, a clear
  included), as mode E "restored" until the satellite confirms it; the proposal still waiting
  for an operator; the alarms neither acknowledged nor cleared (:meth:`Runtime._restore`).
* **Tick.** Each output is ticked when it has something due (a held heading's turn under the
  rate cap, the next keep-alive repeat: ``Output.next_tick_in``), by one loop timer per output,
  not polled; every second the engine gets a clock tick (staleness, silent devices). The status
  is published to stream clients when it changed (at most every ``STATUS_MIN_INTERVAL_S``).
  Nothing is built for the hub that no client takes: with no stream client a compass sample
  costs the engine, the outputs and the listeners only.
* **Deviation.** Every satellite-verified correction (applied, or a confirmation of the one in
  use) is stored as a deviation sample (compass heading, correction) by the writer thread,
  which then refits the curve (app/engine/deviation.py: a few milliseconds for hundreds of
  samples, off the loop) and hands it back to the loop for ``engine.set_deviation``. The
  refit also runs hourly (samples age out after ``deviation_max_age_days``), after a settings
  change and after an operator's reset (``deviation_reset``: every sample excluded, as after a
  compass was moved or replaced), and once at start before the sources start. Nothing of this
  touches the compass path.

* **Clock.** Every timer above goes through ``self._loop`` and every time through
  ``self._clock``. ``satcompass replay`` (app/replay.py) gives the constructor a simulated
  loop driven by the log's time, an :class:`InlineWriter` and a sink for the outputs, and
  feeds records with :meth:`Runtime.feed_at`: the same wiring, run synchronously.

Proposal ids are the engine's; the store keeps them as its row ids, and the engine starts
numbering after the largest id in the store, so an id names one correction for good.

Why one file (for now): the runtime is the composition root (wiring, dispatch, the typed
service the faces call, metrics) and replay drives the same object under a simulated clock
(``scheduler``/``writer``/``output_transport``/``feed_at``). Issue #17 splits it into wiring,
a dispatch table, the service and metrics; one file until that refactor, which must keep serve
and replay byte-identical.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import functools
import importlib
import logging
import math
import os
import sys
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any, TypeVar

from app import auth, geodesy, satellites
from app.broadcast import Hub, Subscription
from app.config import Config, MqttConfig, OutputConfig, setting_range_problem
from app.devices import Received, Source, build_sources
from app.engine import (
    Accept,
    AckAlarm,
    ActionError,
    AlarmCleared,
    AlarmRaised,
    Clear,
    CorrectionApplied,
    CorrectionConfirmed,
    CorrectionInputs,
    CorrectionProposed,
    CorrectionRejected,
    Engine,
    EngineConfig,
    Event,
    HeadingOutput,
    OperatorAction,
    OperatorActionEvent,
    Override,
    Reject,
    StateChanged,
)
from app.engine.deviation import DeviationCurve
from app.engine.deviation import fit as fit_deviation
from app.engine.events import Result
from app.engine.evidence import reason_text
from app.errors import Conflict, Invalid, NotFound, Unavailable, store_unavailable
from app.fieldwork import FieldWork
from app.isotime import iso
from app.nmea.sentences import GGA, GLL, GNS, RMC, VTG
from app.outputs import CallbackTransport, Output, Transport
from app.outputs.kinds import output_transport
from app.store import MAX_PAGE_SIZE, Action, DeviationSample, Proposal, Store, StoreError

log = logging.getLogger("satcompass.runtime")

T = TypeVar("T")

_perf_counter_ns = time.perf_counter_ns
_monotonic = time.monotonic

# an output's timer is armed this much after its tick is due: uvloop's timers count whole
# milliseconds of a clock read at the start of a loop iteration, so they may fire up to ~1.5 ms
# early, and a tick a hair early finds nothing to do (one more wake-up, 1 ms later)
OUTPUT_TIMER_SLACK_S = 0.002
ENGINE_TICK_S = 1.0
STATUS_MIN_INTERVAL_S = 0.5
POSITION_CACHE_S = 0.2
DEVIATION_REFIT_S = 3600.0  # samples age out: refit this often even when none arrive
DEVIATION_MAX_SAMPLES = 5000  # newest first; a year of deployments is a few hundred
DEVIATION_MODEL = "A + B sin c + C cos c + D sin 2c + E cos 2c"
DEVIATION_SIGN = (
    "correction = true heading − compass heading, as a function of the compass heading c "
    "(true-referenced, after variation); corrected heading = c + correction(c)"
)

_PASSTHROUGH_TYPES: dict[type, str] = {GGA: "GGA", RMC: "RMC", VTG: "VTG", GNS: "GNS", GLL: "GLL"}


# --------------------------------------------------------------------------------------------
# the store's writer thread


class _Writer:
    """Runs store calls on one thread, in order. Failures are counted and remembered."""

    def __init__(self) -> None:
        self._pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="store-writer")
        self.pending = 0
        self.failures = 0
        self.last_error: str | None = None
        self.last_error_t: float | None = None
        self.ok_since: float | None = time.time()

    def submit(self, fn: Callable[[], T]) -> concurrent.futures.Future[T]:
        self.pending += 1
        return self._pool.submit(self._run, fn)

    def _run(self, fn: Callable[[], T]) -> T:
        try:
            result = fn()
        except Exception as e:
            self.failures += 1
            self.last_error = str(e) if isinstance(e, StoreError) else f"{type(e).__name__}: {e}"
            self.last_error_t = time.time()
            self.ok_since = None
            log.error("store: %s", self.last_error)
            raise
        else:
            if self.ok_since is None:
                self.ok_since = time.time()
            return result
        finally:
            self.pending -= 1

    def fire(self, fn: Callable[[], object]) -> None:
        """Submit and do not wait; the failure (if any) is counted by ``submit``."""
        fut = self.submit(fn)
        fut.add_done_callback(lambda f: f.exception())  # retrieve, so nothing is logged twice

    @property
    def healthy(self) -> bool:
        return self.ok_since is not None

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=False)


class InlineWriter(_Writer):
    """The writer of a runtime under a simulated clock (``satcompass replay``): each store call
    runs at once on the caller's thread, in order, and its future is done when ``submit``
    returns. Failures are counted as by the writer thread."""

    def __init__(self) -> None:
        super().__init__()
        self._pool.shutdown(wait=False)

    def submit(self, fn: Callable[[], T]) -> concurrent.futures.Future[T]:
        self.pending += 1
        fut: concurrent.futures.Future[T] = concurrent.futures.Future()
        try:
            fut.set_result(self._run(fn))
        except Exception as e:
            fut.set_exception(e)
        return fut

    def close(self) -> None:
        return None


class _FieldWorkHost:
    """The runtime as the field-work service sees it (:class:`app.fieldwork.FieldWorkHost`)."""

    def __init__(self, rt: Runtime) -> None:
        self._rt = rt

    @property
    def store(self) -> Store:
        return self._rt.store

    @property
    def heading_listeners(self) -> list[Callable[[HeadingOutput], None]] | None:
        return self._rt.heading_listeners

    def now(self) -> float:
        return self._rt._clock()

    def latest_heading(self) -> HeadingOutput | None:
        return self._rt._heading

    def heading(self) -> dict[str, Any]:
        return self._rt.heading()

    def compass_timeout_s(self) -> float:
        return float(self._rt.engine.config.compass_timeout_s)

    def submit(self, fn: Callable[[], T]) -> concurrent.futures.Future[T]:
        return self._rt._writer.submit(fn)

    def own(self, task: asyncio.Task[None]) -> None:
        self._rt._tasks.append(task)  # the runtime cancels and awaits its tasks on stop


# --------------------------------------------------------------------------------------------
# the runtime


class Runtime:
    def __init__(
        self,
        config: Config,
        *,
        db_path: str | None = None,
        simulate: str | None = None,
        env: Mapping[str, str] | None = None,
        clock: Callable[[], float] = time.time,
        sim_speed: float = 1.0,
        sim_seed: int = 0,
        scheduler: asyncio.AbstractEventLoop | None = None,
        writer: _Writer | None = None,
        output_transport: Callable[[OutputConfig], Transport] | None = None,
    ) -> None:
        self.config = config
        self.db_path = db_path or config.store.db
        self.simulate = simulate
        self._env = env if env is not None else os.environ
        # Every time the engine and the ages use is steady: the wall clock read once at start,
        # advanced by the monotonic clock. A wall-clock step (NTP, an operator setting the
        # time) cannot freeze a heading as "fresh" or make an age negative.
        wall0, mono0 = clock(), time.monotonic()
        self._clock: Callable[[], float] = lambda: wall0 + (time.monotonic() - mono0)
        self._wall0, self._mono0 = wall0, mono0  # _on_received computes _clock() inline
        # Under a simulated clock (``satcompass replay``, app/replay.py) the scheduler is a
        # loop-like object driven by the log's time: every timer (engine tick, output ticks,
        # status, the curve coming back from the writer) goes through ``self._loop``, so the
        # same wiring runs synchronously; the store writer then runs inline, outputs go where
        # ``output_transport`` says, and the clock is the scheduler's.
        self._scheduler = scheduler
        self._mono_clock: Callable[[], float] = time.monotonic
        if scheduler is not None:
            self._clock = self._mono_clock = scheduler.time
        self._output_transport = output_transport
        # a simulated loop may watch each output's ``due_at`` itself instead of a timer per
        # re-arm (app/replay.py's SimLoop.watch_output: the due time moves with every sample)
        self._watch_output: Callable[..., None] | None = getattr(scheduler, "watch_output", None)
        self._sim_speed = sim_speed
        self._sim_seed = sim_seed
        self.hub = Hub()
        self.store: Store = None  # type: ignore[assignment]  # set by start()
        self.session_secret = ""
        self.engine: Engine = None  # type: ignore[assignment]  # set by start()
        self.sources: list[Source] = []
        self.outputs: list[Output] = []
        self.simulator: Any = None  # app.sim.simulator.Controls in simulate mode
        self._sim_server: Any = None
        self._writer = writer if writer is not None else _Writer()
        self._tasks: list[asyncio.Task[None]] = []
        self._started = False
        self._status_dirty = True
        self._status_published = -math.inf  # loop time of the last status published
        self._status_timer: asyncio.Handle | None = None
        # per output: its timer and the loop time it is due at
        self._output_timers: dict[Output, tuple[asyncio.TimerHandle, float]] = {}
        self._tick_timer: asyncio.TimerHandle | None = None
        self._engine_errors = 0
        self._engine_last_error: str | None = None
        self._heading: HeadingOutput | None = None
        self._passing_through: list[Output] = []  # the outputs that pass GPS sentences through
        self._latency_ns: deque[int] = deque(maxlen=4096)
        self._monitor_hubs: dict[str, Hub] = {}
        self._admin_password: str | None = None
        self._settings_overrides: dict[str, Any] = {}
        self._pos_cache: tuple[float, dict[str, Any] | None, str] | None = None
        # the learned deviation: the samples of the last fit (newest first) and the curve
        self._deviation: tuple[list[DeviationSample], DeviationCurve] | None = None
        self._deviation_refit_at = math.inf
        self._loop: asyncio.AbstractEventLoop | None = None
        self.fieldwork: Any = None  # app.fieldwork.FieldWork (surveys, verifications, bearings)
        # called with every HeadingOutput after the outputs and the hub (each must be O(1))
        self.heading_listeners: list[Callable[[HeadingOutput], None]] = []
        self.mqtt: Any = None  # app.outputs.mqtt.MqttPublisher when [mqtt] is configured
        # called with every other event, after the runtime handled it (replay's report)
        self.event_listeners: list[Callable[[Event], None]] = []

    # ------------------------------------------------------------------------ life cycle

    async def start(self) -> None:
        if self._started:
            return
        self._started = True
        self.store = Store(self.db_path)  # creates its directory
        # a replay (a simulated clock) serves nobody: no first user, no password hash to pay
        self._admin_password = (
            auth.bootstrap_admin(self.store, self._env) if self._scheduler is None else None
        )
        if self._admin_password is not None:
            banner = (
                "\n"
                "  satcompass: first start - created user 'admin' with password\n"
                f"      {self._admin_password}\n"
                "  (shown once; change it in the console, or set SATCOMPASS_ADMIN_PASSWORD on the\n"
                "  first start instead)\n"
            )
            print(banner, file=sys.stderr, flush=True)
        self.session_secret = auth.session_secret(self.store)
        self._settings_overrides = self._load_settings()
        self.engine = self._build_engine()
        self._loop = self._scheduler or asyncio.get_running_loop()
        self._restore()
        # the deviation fit's numpy, imported now: at the first fit it would cost the writer
        # thread some 60 ms (every write queued behind it, an operator's action too)
        importlib.import_module("numpy")
        try:
            self._deviation_loaded(*self._deviation_fit())
        except StoreError as e:
            log.error("deviation samples: %s", e)
        self._deviation_refit_at = self._loop.time() + DEVIATION_REFIT_S
        source_cfgs = list(self.config.sources)
        output_cfgs = list(self.config.outputs)
        if self.simulate:
            source_cfgs, output_cfgs = await self._start_simulator(source_cfgs, output_cfgs)
        self.sources = build_sources(source_cfgs, self._on_received)
        by_name = {s.name: s for s in self.sources}
        for oc in output_cfgs:
            self.outputs.append(self._build_output(oc, by_name))
        self._passing_through = [o for o in self.outputs if o.passthrough]
        for o in self.outputs:
            try:
                await o.transport.start()
            except OSError as e:
                o.health.last_error = f"start: {e}"
                log.error("output %s: %s", o.name, e)
        for s in self.sources:
            s.start()
        self.fieldwork = FieldWork(_FieldWorkHost(self))
        for o in self.outputs:
            self._arm_output(o)
        self._arm_ticker()
        if self.config.mqtt is not None and self._scheduler is None:
            self._start_mqtt(self.config.mqtt)
        log.info(
            "runtime started: %d sources, %d outputs, db %s%s",
            len(self.sources),
            len(self.outputs),
            self.db_path,
            f", simulator {self.simulate}" if self.simulate else "",
        )

    # what start() restored: the provenance of the correction in force (None: none restored)
    _restored: dict[str, Any] | None = None

    def _restore(self) -> None:
        """Hand the engine back what was in force before the restart (see the module
        docstring): the correction by the audit trail, the pending proposal, the open alarms.
        A store that cannot be read restores nothing (logged): the raw compass, mode E."""
        store = self.store
        try:
            in_force = store.correction_in_force()
            pending = store.pending_proposals()
            alarms = store.open_alarms()
        except StoreError as e:
            log.error("restore after restart: %s", e)
            return
        if in_force is not None:
            p = in_force.proposal
            if in_force.origin == "estimated":  # an estimate is made afresh from the curve
                log.info("restart: correction %d was an estimate; not restored", p.id)
            elif -180.0 < p.value_deg <= 180.0:
                self._restored = in_force.provenance()
                self._handle(self.engine.restore(p.value_deg, p.t, p.id))
                log.info(
                    "restart: correction %d (%+.3f°, %s by %s) restored, mode E until the "
                    "satellite confirms it",
                    p.id, p.value_deg, in_force.origin, in_force.applied_by,
                )  # fmt: skip
        stale = list(pending)
        if pending:
            newest = pending[0]
            inputs = _inputs_of(newest)
            if inputs is not None:
                stale = pending[1:]
                self._handle(
                    self.engine.restore_proposal(
                        newest.id, newest.t, newest.value_deg, inputs, newest.reason or ""
                    )
                )
                log.info("restart: proposal %d waits for an operator again", newest.id)
        for old in stale:  # one pending proposal at a time; these lost their superseding write
            self._writer.fire(
                functools.partial(
                    store.update_proposal,
                    old.id,
                    status="superseded",
                    by="engine",
                    reason="superseded at restart",
                )
            )
        seen: set[str] = set()
        for al in alarms:  # newest first: one alarm per kind, the newest
            if al.kind in seen:
                continue
            seen.add(al.kind)
            self._handle(self.engine.restore_alarm(al.kind, al.t, al.message))
            log.info("restart: alarm %s (%d) is active again", al.kind, al.id)

    async def stop(self) -> None:
        if not self._started:
            return
        self._started = False
        for handle, _ in self._output_timers.values():
            handle.cancel()
        self._output_timers.clear()
        if self._tick_timer is not None:
            self._tick_timer.cancel()
            self._tick_timer = None
        if self._status_timer is not None:
            self._status_timer.cancel()
            self._status_timer = None
        self.hub.close_all()
        for h in self._monitor_hubs.values():
            h.close_all()
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        self._tasks.clear()
        if self.mqtt is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self.mqtt.stop(), 3.0)
        for s in self.sources:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(s.stop(), 3.0)
        for o in self.outputs:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(o.transport.stop(), 3.0)
        if self._sim_server is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._sim_server.stop(), 3.0)
        await asyncio.get_running_loop().run_in_executor(None, self._writer.close)
        if self.store is not None:
            self.store.close()

    # ------------------------------------------------------------------------ building

    def _start_mqtt(self, cfg: MqttConfig) -> None:
        """The broker publisher (app/outputs/mqtt.py): its own task, reading what the runtime
        already made; it never runs on the heading path."""
        from app.outputs.mqtt import MqttPublisher  # aiomqtt only when a broker is configured

        self.mqtt = MqttPublisher(
            cfg,
            store=self.store,
            cursor_path=Path(f"{self.db_path}.mqtt-cursor.json"),
            heading=self.heading,
            status=self.status,
            row=self._row,
        )
        self.mqtt.start()

    def _load_settings(self) -> dict[str, Any]:
        """Settings changed through the API (admin) override the configuration file."""
        out: dict[str, Any] = {}
        for key in ("satellite", "method", "approval", "thresholds"):
            try:
                v = self.store.get_setting(key)
            except StoreError as e:
                log.error("settings: %s", e)
                continue
            if v is not None:
                out[key] = v
        return out

    def _engine_config(self) -> EngineConfig:
        values: dict[str, Any] = dict(self.config.engine)
        values.update(self._settings_overrides.get("thresholds", {}))
        return EngineConfig.from_mapping(values)

    def _satellite(self) -> satellites.Satellite:
        spec = self._settings_overrides.get("satellite", self.config.satellite.name)
        return satellites.resolve(str(spec))

    def _build_engine(self) -> Engine:
        try:
            next_id = self.store.max_proposal_id() + 1
        except StoreError as e:
            log.error("store: %s", e)
            next_id = 1
        return Engine(
            self._engine_config(),
            self._satellite(),
            self._settings_overrides.get("method", self.config.method),
            self._settings_overrides.get("approval", self.config.approval),
            next_id=next_id,
        )

    async def _start_simulator(
        self, source_cfgs: list[Any], output_cfgs: list[OutputConfig]
    ) -> tuple[list[Any], list[OutputConfig]]:
        """Serve the simulated devices on 127.0.0.1 and connect to them as to real ones."""
        from app.config import TcpSourceConfig
        from app.sim.serve import SimulatorServer
        from app.sim.simulator import Controls, Simulator

        assert self.simulate is not None
        sim = Simulator(self.simulate, seed=self._sim_seed)
        self._sim_server = SimulatorServer(sim, speed=self._sim_speed)
        addrs = await self._sim_server.serve_tcp("127.0.0.1", 0)
        await self._sim_server.start()
        self.simulator = Controls(sim)
        sources = [
            TcpSourceConfig.model_validate(
                {
                    "name": f"sim-{role}",
                    "role": role,
                    "kind": "tcp",
                    "host": host,
                    "port": port,
                    "no_data_timeout_s": 5,
                }
            )
            for role, (host, port) in addrs.items()
        ]
        outputs = list(output_cfgs)
        # the corrected heading goes back to the simulated ACU, as it would to a real one
        outputs.append(
            OutputConfig.model_validate(
                {"name": "sim-acu-heading", "to_acu": "sim-acu", "sentences": ["HDT"]}
            )
        )
        log.info("simulator %s serving %s", self.simulate, addrs)
        return source_cfgs + sources, outputs

    def _build_output(self, oc: OutputConfig, sources: dict[str, Source]) -> Output:
        transport: Transport
        if self._output_transport is not None:
            transport = self._output_transport(oc)
        elif oc.to_acu is not None:
            src = sources[oc.to_acu]
            transport = CallbackTransport(f"to {src.name}", self._writer_to(src))
        else:
            transport = output_transport(oc)  # its kind's line in app/outputs/kinds.py
        return Output(
            oc.name,
            transport,
            sentences=oc.sentences,
            talker=oc.talker,
            rate_hz=oc.rate_hz,
            passthrough=oc.pass_through,
            decimals=oc.decimals,
            clock=self._mono_clock,
        )

    def _writer_to(self, src: Source) -> Callable[[bytes], None]:
        """Writes to a source's link without waiting; a write still in flight drops the next."""
        busy: list[asyncio.Task[bool]] = []

        def done(task: asyncio.Task[bool]) -> None:
            if not task.cancelled() and task.exception() is not None:
                log.warning("write to %s failed: %r", src.name, task.exception())

        def send(data: bytes) -> None:
            if busy and not busy[0].done():
                return
            task = asyncio.get_running_loop().create_task(src.write(data))
            task.add_done_callback(done)
            busy[:] = [task]

        return send

    # ------------------------------------------------------------------------ the hot path

    def _on_received(self, rec: Received) -> None:
        t0 = _perf_counter_ns()
        result = rec.result
        try:
            # the steady time of now (the line was completed a moment ago), not the source's
            # wall-clock stamp
            now = self._wall0 + (_monotonic() - self._mono0)  # self._clock(), without the call
            events = self.engine.feed(now, rec.role, result)
        except Exception as e:  # the engine must not raise; if it does, count and go on
            self._engine_errors += 1
            self._engine_last_error = f"{type(e).__name__}: {e}"
            log.exception("engine failed on %r", rec.raw_line)
            events = []
        if events:
            self._handle(events)
        if self._passing_through:
            kind = _PASSTHROUGH_TYPES.get(type(result))
            if kind is not None:
                for o in self._passing_through:
                    o.offer_sentence(kind, rec.raw_line)
        self._latency_ns.append(_perf_counter_ns() - t0)
        if not self._monitor_hubs:
            return
        hub = self._monitor_hubs.get(rec.source_name)
        if hub is not None and hub.clients:
            rejected = getattr(rec.result, "reason", None)
            hub.publish(
                "sentence",
                {
                    "t": iso(rec.t_received),
                    "source": rec.source_name,
                    "line": rec.raw_line,
                    "ok": rejected is None,
                    "reason": rejected,
                },
            )

    def feed_at(self, t: float, role: str, result: Any, raw_line: str) -> None:
        """One sentence at time ``t`` (a simulated clock's: ``satcompass replay``): the engine,
        then its events handled and GPS sentences passed through, as :meth:`_on_received`
        does for a live line."""
        try:
            events = self.engine.feed(t, role, result)  # type: ignore[arg-type]
        except Exception as e:  # the engine must not raise; if it does, count and go on
            self._engine_errors += 1
            self._engine_last_error = f"{type(e).__name__}: {e}"
            log.exception("engine failed on %r", raw_line)
            events = []
        if events:
            if len(events) == 1 and type(events[0]) is HeadingOutput:  # a compass sample
                try:  # _handle, without its loop
                    self._on_heading(events[0])
                except Exception as e:
                    self._engine_errors += 1
                    self._engine_last_error = f"{type(e).__name__}: {e}"
                    log.exception("handling %r", events[0])
            else:
                self._handle(events)
        if self._passing_through:
            kind = _PASSTHROUGH_TYPES.get(type(result))
            if kind is not None:
                for o in self._passing_through:
                    o.offer_sentence(kind, raw_line)

    def _handle(self, events: list[Event]) -> None:
        for ev in events:
            try:
                self._handle_one(ev)
            except Exception as e:
                self._engine_errors += 1
                self._engine_last_error = f"{type(e).__name__}: {e}"
                log.exception("handling %r", ev)

    def _on_heading(self, ev: HeadingOutput) -> None:
        self._heading = ev
        for o in self.outputs:
            if o.offer_heading(ev.heading_deg, ev.mode):
                self._arm_output(o)  # held: its tick is due sooner than the armed one
        hub = self.hub
        if hub.clients and hub.wants("heading"):  # built only for a client that takes it
            hub.publish("heading", self._heading_dict(ev))
        for listener in self.heading_listeners:
            listener(ev)

    def _handle_one(self, ev: Event) -> None:
        if type(ev) is HeadingOutput:  # nearly every event: one per compass sample
            self._on_heading(ev)
            return
        self._status_changed()
        for listener in self.event_listeners:
            listener(ev)
        if isinstance(ev, StateChanged):
            return
        if isinstance(ev, CorrectionProposed):
            self._persist_proposal(ev.id, ev.t, ev.value_deg, "proposed", ev.reason, ev.inputs)
            self.hub.publish("proposal", self._proposal_event(ev.id, ev.value_deg, "proposed", ev))
        elif isinstance(ev, CorrectionApplied):
            self._persist_applied(ev)
            if ev.source == "satellite" and ev.inputs is not None:
                self._deviation_sample(ev.id, ev.t, ev.inputs.compass_deg, ev.value_deg)
            self.hub.publish("correction", self._proposal_event(ev.id, ev.value_deg, "applied", ev))
        elif isinstance(ev, CorrectionRejected):
            status = "rejected" if ev.author != "engine" else "superseded"
            store = self.store
            self._persist(
                lambda: store.update_proposal(ev.id, status=status, by=ev.author, reason=ev.reason)
            )
            self.hub.publish("correction", self._proposal_event(ev.id, ev.value_deg, status, ev))
        elif isinstance(ev, CorrectionConfirmed):
            self._deviation_sample(ev.id, ev.t, ev.inputs.compass_deg, ev.measured_deg)
            self.hub.publish(
                "correction", self._proposal_event(ev.id, ev.value_deg, "confirmed", ev)
            )
        elif isinstance(ev, AlarmRaised):
            store = self.store
            self._persist(lambda: store.add_alarm(t=ev.t, kind=ev.alarm, message=ev.message))
            self.hub.publish(
                "alarm",
                {"alarm": ev.alarm, "message": ev.message, "latched": ev.latched, "t": iso(ev.t)},
            )
        elif isinstance(ev, AlarmCleared):
            store = self.store
            self._persist(
                lambda: store.clear_alarms(
                    ev.alarm, by=ev.author or "engine", reason=ev.reason, at=ev.t
                )
            )
            self.hub.publish(
                "alarm",
                {"alarm": ev.alarm, "cleared": True, "reason": ev.reason, "author": ev.author,
                 "t": iso(ev.t)},
            )  # fmt: skip
        elif isinstance(ev, OperatorActionEvent):
            self.hub.publish("action", {k: v for k, v in asdict(ev).items()} | {"t": iso(ev.t)})

    # inside _act: the store writes the engine's events call for, run in the action's
    # transaction instead of each on its own (None: each is fired on its own)
    _collecting: list[Callable[[], object]] | None = None
    _refit_after_action = False

    def _persist(self, fn: Callable[[], object]) -> None:
        """Queue one store write for the engine's events: fired on the writer thread, or, while
        an operator action is handled, collected to commit with the action's record."""
        if self._collecting is not None:
            self._collecting.append(fn)
        else:
            self._writer.fire(fn)

    def _persist_proposal(
        self,
        pid: int,
        t: float,
        value: float,
        status: str,
        reason: str | None,
        inputs: CorrectionInputs | None,
        decided_by: str | None = None,
    ) -> None:
        store = self.store
        kw: dict[str, Any] = {}
        if inputs is not None:
            kw = {
                "ref_az_deg": inputs.ref_az_deg,
                "pointing_az_deg": inputs.pointing_az_deg,
                "compass_deg": inputs.compass_deg,
                "lat": inputs.lat,
                "lon": inputs.lon,
                "alt_m": inputs.alt_m,
                "satellite_name": inputs.satellite,
                "satellite_lon_deg": inputs.sat_lon_deg,
                "method": inputs.method,
                "results": [asdict(r) for r in inputs.results],
                "inputs": inputs.as_dict(),
            }
        deployment = str(self.engine.snapshot().deployment) if self.engine else None
        self._persist(
            lambda: store.add_proposal(
                proposal_id=pid,
                t=t,
                value_deg=value,
                status=status,
                reason=reason,
                deployment_id=deployment,
                decided_by=decided_by,
                **kw,
            )
        )

    def _persist_applied(self, ev: CorrectionApplied) -> None:
        store = self.store
        if ev.source == "restored":
            return
        if ev.source == "estimated":
            self._persist_estimate(ev)
            return
        if ev.source == "override" or (ev.inputs is not None and ev.author == "engine"):
            # applied at once: an override, or an automatic approval (no pending row exists)
            self._persist_proposal(
                ev.id, ev.t, ev.value_deg, "applied",
                ev.reason or ("override" if ev.source == "override" else "auto approval"),
                ev.inputs, decided_by=ev.author,
            )  # fmt: skip
        else:
            self._persist(
                lambda: store.update_proposal(
                    ev.id, status="applied", by=ev.author, reason=ev.reason
                )
            )

    def _persist_estimate(self, ev: CorrectionApplied) -> None:
        """An estimated correction: a row applied at once, method "deviation", at the compass
        heading the curve was evaluated at."""
        store = self.store
        est = ev.estimate
        deployment = str(self.engine.snapshot().deployment) if self.engine else None
        reason = ev.reason or "deviation curve"
        if est is not None:
            reason = (
                f"estimated from the deviation curve: ±{est.uncertainty_deg:.2f}° "
                f"({est.samples} samples)"
            )
        self._persist(
            lambda: store.add_proposal(
                proposal_id=ev.id,
                t=ev.t,
                value_deg=ev.value_deg,
                status="applied",
                reason=reason,
                compass_deg=est.compass_deg if est is not None else None,
                method="deviation",
                deployment_id=deployment,
                decided_by=ev.author,
            )
        )

    # ------------------------------------------------------------------------ deviation

    def _deviation_sample(self, cid: int, t: float, compass: float, correction: float) -> None:
        """Store one satellite-verified (compass heading, correction) and refit after it."""
        store = self.store
        deployment = str(self.engine.snapshot().deployment)
        self._persist(
            lambda: store.add_deviation_sample(
                t=t,
                compass_deg=compass,
                correction_deg=correction,
                deployment_id=deployment,
                proposal_id=cid,
            )
        )
        self._refit_deviation()

    def _deviation_fit(self) -> tuple[list[DeviationSample], DeviationCurve]:
        """Read the samples in use and fit them (blocking: the writer thread, or at start)."""
        cfg = self.engine.config
        since = self._clock() - cfg.deviation_max_age_days * 86400.0
        rows: list[DeviationSample] = []
        before: int | None = None
        while len(rows) < DEVIATION_MAX_SAMPLES:
            page = self.store.list_deviation_samples(
                since_t=since, limit=MAX_PAGE_SIZE, before_id=before
            )
            rows.extend(page)
            if len(page) < MAX_PAGE_SIZE:
                break
            before = page[-1].id
        rows = rows[:DEVIATION_MAX_SAMPLES]
        curve = fit_deviation(
            [(r.compass_deg, r.correction_deg) for r in rows], cfg.deviation_limits()
        )
        return rows, curve

    def _refit_deviation(self) -> None:
        """Refit on the writer thread (after every write queued so far); the curve reaches the
        engine on the loop."""
        loop = self._loop
        if loop is None:
            return
        if self._collecting is not None:  # the sample commits with the action: refit after it
            self._refit_after_action = True
            return
        fut = self._writer.submit(self._deviation_fit)

        def done(
            f: concurrent.futures.Future[tuple[list[DeviationSample], DeviationCurve]],
        ) -> None:
            if f.cancelled() or f.exception() is not None:
                return
            rows, curve = f.result()
            with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
                loop.call_soon_threadsafe(self._deviation_loaded, rows, curve)

        fut.add_done_callback(done)

    def _deviation_loaded(self, rows: list[DeviationSample], curve: DeviationCurve) -> None:
        self._deviation = (rows, curve)
        self._status_changed()
        try:
            events = self.engine.set_deviation(curve)
        except Exception as e:
            self._engine_errors += 1
            self._engine_last_error = f"{type(e).__name__}: {e}"
            log.exception("engine set_deviation")
            return
        self._handle(events)
        self._refresh_heading()

    def deviation(self, step_deg: float = 5.0) -> dict[str, Any]:
        """The learned curve: coefficients, quality, the samples with residuals, and the curve
        sampled every ``step_deg``."""
        got = self._deviation
        rows, curve = got if got is not None else ([], fit_deviation([]))
        cfg = self.engine.config
        out: dict[str, Any] = curve.as_dict()
        out.update(
            model=DEVIATION_MODEL,
            sign_convention=DEVIATION_SIGN,
            max_age_days=cfg.deviation_max_age_days,
            limits={
                "min_samples": cfg.deviation_min_samples,
                "min_quadrants": cfg.deviation_min_quadrants,
                "max_condition": cfg.deviation_max_condition,
                "max_rms_deg": cfg.deviation_max_rms_deg,
                "min_headings": cfg.deviation_min_headings,
            },
        )
        has_curve = curve.coefficients is not None
        samples = []
        for i, r in enumerate(rows):
            residual = curve.residuals[i] if has_curve and i < len(curve.residuals) else None
            samples.append(
                {
                    "id": r.id,
                    "t": r.t,
                    "t_iso": iso(r.t),
                    "compass_deg": r.compass_deg,
                    "correction_deg": r.correction_deg,
                    "predicted_deg": curve.predict(r.compass_deg) if has_curve else None,
                    "residual_deg": residual
                    if residual is not None and math.isfinite(residual)
                    else None,
                    "deployment_id": r.deployment_id,
                    "proposal_id": r.proposal_id,
                }
            )
        out["samples"] = samples
        out["curve"] = curve.sampled(step_deg)
        applied = self.engine.snapshot().applied
        out["estimate_in_force"] = (
            applied
            if applied is not None
            and applied.get("source") == "estimated"
            and applied["stale_reason"] == "estimated"
            else None
        )
        return out

    async def deviation_reset(
        self, reason: str, author: str, remote: str | None, role: str | None = None
    ) -> dict[str, Any]:
        """The compass was moved or replaced: exclude every current sample from the fit (each
        change audited), record the action, refit (the curve becomes insufficient)."""
        reason = reason.strip() if isinstance(reason, str) else ""
        if not reason:
            raise Invalid("a reason is required", field="reason")
        if why := auth.text_problem(reason):
            raise Invalid(why, field="reason")
        store = self.store

        def job() -> tuple[Any, int, tuple[list[DeviationSample], DeviationCurve]]:
            ids: list[int] = []
            before: int | None = None
            while True:
                page = store.list_deviation_samples(limit=MAX_PAGE_SIZE, before_id=before)
                ids.extend(r.id for r in page)
                if len(page) < MAX_PAGE_SIZE:
                    break
                before = page[-1].id
            for sample_id in ids:
                store.set_deviation_sample_excluded(sample_id, True, by=author, reason=reason)
            action = store.record_action(
                author=author,
                action="deviation_reset",
                role=role,
                value={"excluded": len(ids)},
                reason=reason,
                remote_addr=remote,
                t=self._clock(),
            )
            return action, len(ids), self._deviation_fit()

        try:
            action, n, (rows, curve) = await asyncio.wrap_future(self._writer.submit(job))
        except StoreError as e:
            raise Unavailable(f"deviation reset failed: {e}") from None
        self._deviation_loaded(rows, curve)
        return {"action": self._row(action), "excluded": n, "deviation": self.deviation()}

    def _refresh_heading(self) -> None:
        """After an action or a settings change, the heading with the new correction goes out
        at once rather than with the next compass sample."""
        h = self._heading
        if h is None:
            return
        now_out = self.engine.heading_now()  # not a snapshot: this runs at every tick
        if (now_out[1], now_out[3], now_out[4], now_out[5]) == (
            h.heading_deg, h.mode, h.uncertainty_deg, h.correction_id
        ):  # fmt: skip
            return
        st = self.engine.snapshot()
        # a new heading now (not a second one at the last compass sample's time: listeners
        # such as the bearing service's history keep one heading per time)
        now = max(self._clock(), h.t + 1e-3)
        self._handle_one(
            HeadingOutput(
                now, st.heading_raw_deg, st.heading_deg, st.correction_deg, st.mode,
                st.uncertainty_deg, st.correction_id, reason=st.reason, since_t=st.since_t,
            )
        )  # fmt: skip

    # ------------------------------------------------------------------------ ticking

    def _arm_ticker(self) -> None:
        """The engine's clock tick, every ENGINE_TICK_S on the runtime's loop (a timer, so a
        simulated loop drives it as it drives the outputs)."""
        if self._loop is not None and self._started:
            self._tick_timer = self._loop.call_later(ENGINE_TICK_S, self._tick)

    def _tick(self) -> None:
        assert self._loop is not None
        now = self._loop.time()
        try:
            self._handle(self.engine.tick(self._clock()))
            # e.g. the compass fell silent: consumers get V now, not a repeated heading
            self._refresh_heading()
        except Exception as e:
            self._engine_errors += 1
            self._engine_last_error = f"{type(e).__name__}: {e}"
            log.exception("engine tick")
        if now >= self._deviation_refit_at:
            self._deviation_refit_at = now + DEVIATION_REFIT_S
            self._refit_deviation()
        self._arm_ticker()

    def _arm_output(self, o: Output) -> None:
        """Have ``o.tick()`` called when the output has something due (re-armed after each)."""
        loop = self._loop
        if loop is None or not self._started:
            return
        if self._watch_output is not None:  # the loop fires it at o.due_at (+ the slack)
            self._watch_output(o, self._output_due, OUTPUT_TIMER_SLACK_S)
            return
        delay = o.next_tick_in() + OUTPUT_TIMER_SLACK_S
        due = loop.time() + delay
        armed = self._output_timers.get(o)
        if armed is not None:
            if armed[1] <= due:
                return  # the armed timer comes first: it looks again then
            armed[0].cancel()
        self._output_timers[o] = (loop.call_later(delay, self._output_due, o), due)

    def _output_due(self, o: Output) -> None:
        self._output_timers.pop(o, None)
        try:
            o.tick()  # a consumer's failure is the output's (counted in its health), never ours
        finally:
            self._arm_output(o)

    def _status_changed(self) -> None:
        """The status changed: publish it to stream clients soon, at most every
        STATUS_MIN_INTERVAL_S (several changes in between go out as one)."""
        self._status_dirty = True
        loop = self._loop
        if self._status_timer is not None or loop is None or not self.hub.clients:
            return
        delay = self._status_published + STATUS_MIN_INTERVAL_S - loop.time()
        self._status_timer = loop.call_later(max(0.0, delay), self._publish_status)

    def _publish_status(self) -> None:
        self._status_timer = None
        if not self._status_dirty or not self._started:
            return
        self._status_dirty = False
        assert self._loop is not None
        self._status_published = self._loop.time()
        if self.hub.clients:
            self.hub.publish("status", self.status())

    # ------------------------------------------------------------------------ reads

    def _position_and_step(self) -> tuple[dict[str, Any] | None, str]:
        """The engine's position and step, from a snapshot at most POSITION_CACHE_S old: the
        heading (10 Hz per stream client, and every GET /heading) must not build a full
        snapshot each time; the GPS moves it at 1-2 Hz."""
        now = self._clock()
        cached = self._pos_cache
        if cached is None or now - cached[0] > POSITION_CACHE_S:
            st = self.engine.snapshot()
            cached = self._pos_cache = (now, st.position, st.step)
        _, p, step = cached
        if p is None:
            return None, step
        pos = {
            "lat": p["lat"],
            "lon": p["lon"],
            "alt_m": p["alt_m"],
            "sog_kn": p.get("sog_kn"),
            "age_s": max(0.0, now - p["t"]),
        }
        return pos, step

    def _heading_dict(self, h: HeadingOutput | None) -> dict[str, Any]:
        snap_pos, state = self._position_and_step()
        if h is not None:
            state = getattr(h, "step", None) or state
        if h is None:
            return {
                "time": iso(self._clock()),
                "age_s": None,
                "heading_deg": None,
                "heading_raw_deg": None,
                "correction_deg": None,
                "mode": "V",
                "uncertainty_deg": None,
                "correction_id": None,
                "state": state,
                "position": snap_pos,
                "reason": "invalid",
                "reason_text": reason_text("invalid", None),
                "since": None,
            }
        return {
            "time": iso(h.t),
            "age_s": max(0.0, self._clock() - h.t),
            "heading_deg": h.heading_deg,
            "heading_raw_deg": h.heading_raw_deg,
            "correction_deg": h.correction_deg,
            "mode": h.mode,
            "uncertainty_deg": h.uncertainty_deg,
            "correction_id": h.correction_id,
            "state": state,
            "position": snap_pos,
            "reason": h.reason,
            "reason_text": self.engine.reason_text(h.reason, h.since_t),
            "since": iso(h.since_t) if h.since_t is not None else None,
        }

    def heading(self) -> dict[str, Any]:
        h = self._heading
        d = self._heading_dict(h)
        # a heading older than the compass timeout is no heading (the engine's tick says so
        # too, within a second; this answers exactly)
        if (
            h is not None
            and d["age_s"] is not None
            and (d["age_s"] > self.engine.config.compass_timeout_s)
        ):
            d.update(heading_deg=None, heading_raw_deg=None, mode="V", uncertainty_deg=None)
            d.update(reason="invalid", reason_text=reason_text("invalid", None))
        return d

    def status(self) -> dict[str, Any]:
        st = self.engine.snapshot()
        now = self._clock()
        acu = None
        if st.acu is not None:
            acu = dict(st.acu)
            acu["age_s"] = max(0.0, now - acu["t"]) if acu.get("t") is not None else None
            acu["t"] = iso(acu.get("t"))
        # where the satellite is from here now (not from the last result, which may be from
        # another site or satellite)
        reference = expected_el = None
        if st.position is not None:
            pos = st.position
            try:
                ref = geodesy.reference_azimuth(
                    pos["lat"], pos["lon"], self.engine.satellite.lon_deg, pos["alt_m"] or 0.0,
                    self.engine.method,
                )  # fmt: skip
                reference = ref.azimuth_deg
                expected_el = geodesy.expected_elevation(
                    pos["lat"], pos["lon"], self.engine.satellite.lon_deg, pos["alt_m"] or 0.0
                )
            except ValueError:  # e.g. Vincenty not converging: say nothing rather than garbage
                pass
        pointing = acu.get("pointing_deg") if acu else None
        proposal = None
        if st.proposal is not None:
            proposal = dict(st.proposal) | {"status": "proposed", "t": iso(st.proposal["t"])}
        return {
            "state": st.step,
            "step": st.step_text,
            "window": {"fill": st.window_fill, "size": st.window_size},
            "results": {
                "count": len(st.results),
                "needed": st.results_required,
                "values_deg": list(st.results),
            },
            "blocking": {"gate": st.gate, "reason": st.gate_text} if st.gate else None,
            "gate_counts": st.gate_counts,
            "reference_az_deg": reference,
            "pointing_az_deg": pointing,
            "expected_elevation_deg": expected_el,
            "heading": self.heading(),
            "applied": self._applied_dict(st.applied),
            "acu": acu,
            "compass": st.compass,
            "position": st.position,
            "satellite": st.satellite,
            "method": st.method,
            "approval": st.approval,
            "deployment": st.deployment,
            "proposal": proposal,
            "alarms": [dict(a) | {"t": iso(a["t"])} for a in st.alarms],
            "counts": st.counts,
            "rejected_by_reason": st.rejected_by_reason,
            "deviation": st.deviation,
            "attitude": st.attitude,
            "sources": {s.name: s.health() for s in self.sources},
            "outputs": {o.name: o.health_dict() for o in self.outputs},
            "store": self._store_health(),
            "engine_errors": self._engine_errors,
            "mqtt": self.mqtt.health() if self.mqtt is not None else None,
            "simulate": (self._sim_status() if self.simulator is not None else None),
        }

    def _applied_dict(self, applied: dict[str, Any] | None) -> dict[str, Any] | None:
        """The engine's applied correction; a restored one also says where it came from
        (``restored_from``: the audit trail's provenance of it)."""
        r = self._restored
        if applied is None or r is None or applied.get("source") != "restored":
            return applied
        if applied.get("id") != r["correction_id"]:
            return applied
        return applied | {"restored_from": r | {"applied_at": iso(r["applied_at"])}}

    def _store_health(self) -> dict[str, Any]:
        w = self._writer
        return {
            "ok": w.healthy,
            "pending_writes": w.pending,
            "failures": w.failures,
            "last_error": w.last_error,
            "last_error_t": iso(w.last_error_t),
        }

    def ready(self) -> tuple[bool, dict[str, Any]]:
        ok = self._started and self.engine is not None and self._writer.healthy
        return ok, {"engine": self.engine is not None, "store": self._store_health()}

    def _proposal_event(self, pid: int, value: float, status: str, ev: Any) -> dict[str, Any]:
        out: dict[str, Any] = {"id": pid, "value_deg": value, "status": status, "t": iso(ev.t)}
        for k in ("reason", "author", "source"):
            if hasattr(ev, k):
                out[k] = getattr(ev, k)
        inputs = getattr(ev, "inputs", None)
        if inputs is not None:
            out["inputs"] = inputs.as_dict()
        return out

    def _row(self, p: Any) -> dict[str, Any]:
        d = asdict(p)
        for k in ("t", "decided_at", "created_at"):
            if k in d and isinstance(d[k], float):
                d[k + "_iso"] = iso(d[k])
        return d

    def corrections(
        self,
        *,
        limit: int = 50,
        offset: int = 0,
        since: float | None = None,
        until: float | None = None,
        status: str | None = None,
    ) -> dict[str, Any]:
        try:
            items = self.store.list_proposals(
                limit=limit, offset=offset, since_t=since, until_t=until, status=status
            )
            total = self.store.count_proposals(since_t=since, until_t=until, status=status)
        except StoreError as e:
            raise store_unavailable(e) from None
        return {"items": [self._row(p) for p in items], "total": total}

    def correction(self, correction_id: int) -> dict[str, Any] | None:
        try:
            p = self.store.get_proposal(correction_id)
        except StoreError as e:
            raise store_unavailable(e) from None
        return None if p is None else self._row(p)

    def actions(
        self,
        *,
        limit: int = 50,
        offset: int = 0,
        since: float | None = None,
        until: float | None = None,
    ) -> dict[str, Any]:
        try:
            items = self.store.list_actions(
                limit=limit, offset=offset, since_t=since, until_t=until
            )
            total = self.store.count_actions(since_t=since, until_t=until)
        except StoreError as e:
            raise store_unavailable(e) from None
        return {"items": [self._row(a) for a in items], "total": total}

    def satellites(self) -> list[dict[str, Any]]:
        return [s.as_dict() for s in satellites.CATALOG]

    def settings(self) -> dict[str, Any]:
        e = self.engine
        return {
            "satellite": e.satellite.as_dict(),
            "method": e.method,
            "approval": e.approval,
            "thresholds": e.config.as_dict(),
        }

    # ------------------------------------------------------------------------ streams

    def subscribe(self, kinds: list[str] | None = None) -> Subscription:
        sub = self.hub.subscribe(kinds)
        # a new client starts with the current picture, not a blank until the next change
        sub._offer("status", self.status(), True)
        sub._offer("heading", self.heading(), True)
        return sub

    def monitor(self, source_name: str) -> Subscription:
        if source_name not in {s.name for s in self.sources}:
            raise NotFound(f"no source named {source_name!r}")
        hub = self._monitor_hubs.setdefault(source_name, Hub())
        return hub.subscribe()

    # ------------------------------------------------------------------------ actions

    async def _act(
        self,
        action: OperatorAction,
        *,
        author: str,
        remote: str | None,
        name: str,
        target: int | str | None = None,
        value: Any = None,
        reason: str | None = None,
        role: str | None = None,
    ) -> dict[str, Any]:
        if reason is not None and (why := auth.text_problem(reason)):
            raise Invalid(why, field="reason")
        try:
            events = self.engine.operator(self._clock(), action)
        except ActionError as e:
            cls = Conflict if isinstance(e, Conflict) else Invalid
            raise cls(e.message) from None
        store = self.store
        ops: list[Callable[[], object]] = []
        self._collecting, self._refit_after_action = ops, False
        try:
            self._handle(events)
        finally:
            self._collecting = None
        self._refresh_heading()
        now = self._clock()
        if isinstance(action, AckAlarm):  # first: acknowledging a latched alarm also clears it
            ops.insert(0, lambda: store.acknowledge_alarms(action.alarm, by=author, at=now))
        elif isinstance(action, Clear):
            ops.append(lambda: store.clear_correction(by=author, reason=reason))

        def commit() -> Action:
            # the state change and its record: one transaction, durable before the answer
            with store.transaction(f"operator action {name}"):
                for op in ops:
                    op()
                return store.record_action(
                    author=author,
                    action=name,
                    role=role,
                    target_id=target,
                    value=value,
                    reason=reason,
                    remote_addr=remote,
                    t=self._clock(),
                )

        fut = self._writer.submit(commit)
        if self._refit_after_action:
            self._refit_after_action = False
            self._refit_deviation()  # queued behind the commit: the fit sees the new sample
        try:
            recorded = await asyncio.wrap_future(fut)
        except StoreError as e:
            raise Unavailable(
                f"the action was carried out but could not be recorded: {e} (it is not "
                "restored after a restart)"
            ) from None
        return {"action": self._row(recorded), "heading": self.heading(), "status": self.status()}

    async def accept(
        self, proposal_id: int, author: str, remote: str | None, role: str | None = None
    ) -> dict[str, Any]:
        return await self._act(
            Accept(proposal_id, author), author=author, remote=remote, name="accept",
            target=proposal_id, role=role,
        )  # fmt: skip

    async def reject(
        self,
        proposal_id: int,
        author: str,
        reason: str,
        remote: str | None,
        role: str | None = None,
    ) -> dict[str, Any]:
        return await self._act(
            Reject(proposal_id, author, reason), author=author, remote=remote, name="reject",
            target=proposal_id, reason=reason, role=role,
        )  # fmt: skip

    async def override(
        self,
        value_deg: float,
        author: str,
        reason: str,
        remote: str | None,
        role: str | None = None,
    ) -> dict[str, Any]:
        if not (math.isfinite(value_deg) and -180.0 < value_deg <= 180.0):
            raise Invalid("value_deg must be in (-180, 180]", field="value_deg")
        return await self._act(
            Override(value_deg, author, reason), author=author, remote=remote, name="override",
            value=value_deg, reason=reason, role=role,
        )  # fmt: skip

    async def clear(
        self, author: str, reason: str | None, remote: str | None, role: str | None = None
    ) -> dict[str, Any]:
        return await self._act(
            Clear(author, reason), author=author, remote=remote, name="clear", reason=reason,
            role=role,
        )  # fmt: skip

    async def ack_alarm(
        self, alarm: str, author: str, remote: str | None, role: str | None = None
    ) -> dict[str, Any]:
        return await self._act(
            AckAlarm(alarm, author), author=author, remote=remote, name="ack_alarm", target=alarm,
            role=role,
        )  # fmt: skip

    async def put_settings(
        self, changes: dict[str, Any], author: str, remote: str | None, role: str | None = None
    ) -> dict[str, Any]:
        """Validate every change first (nothing applied if one is bad), then apply and persist."""
        new_sat = None
        if "satellite" in changes:
            try:
                new_sat = satellites.resolve(str(changes["satellite"]))
            except ValueError as e:
                raise Invalid(str(e), field="satellite") from None
        new_cfg = None
        if "thresholds" in changes:
            for key, value in changes["thresholds"].items():
                if why := setting_range_problem(key, value):
                    raise Invalid(why, field=f"thresholds.{key}")
            merged = dict(self._settings_overrides.get("thresholds", {}))
            merged.update(changes["thresholds"])
            values = dict(self.config.engine) | merged
            try:
                new_cfg = EngineConfig.from_mapping(values)
            except (ValueError, TypeError) as e:
                raise Invalid(str(e), field="thresholds") from None
            changes = changes | {"thresholds": merged}
        events: list[Event] = []
        if new_sat is not None:
            events += self.engine.set_satellite(new_sat)
        if "method" in changes:
            events += self.engine.set_method(changes["method"])
        if "approval" in changes:
            events += self.engine.set_approval(changes["approval"])
        if new_cfg is not None:
            events += self.engine.set_config(new_cfg)
        self._handle(events)
        self._refresh_heading()
        if new_cfg is not None:
            self._refit_deviation()  # the fit's limits or the samples' age may have changed
        self._settings_overrides.update(changes)
        store = self.store

        def persist() -> None:
            with store.transaction("settings"):  # the settings and their record: one commit
                for k, v in changes.items():
                    store.put_setting(k, v, by=author)
                store.record_action(
                    author=author, action="settings", role=role, value=changes,
                    remote_addr=remote, t=self._clock(),
                )  # fmt: skip

        try:
            await asyncio.wrap_future(self._writer.submit(persist))
        except StoreError as e:
            raise Unavailable(f"settings applied but not saved: {e}") from None
        self._status_changed()
        return self.settings()

    async def sim_action(
        self, what: str, author: str, remote: str | None, role: str | None = None, **params: Any
    ) -> dict[str, Any]:
        sim = self.simulator
        if sim is None:
            raise NotFound("the demo controls exist only in simulate mode")
        result: Any = None
        try:
            if what == "drive":
                result = sim.drive_to(params.get("heading_deg"), params.get("distance_m", 2000.0))
            elif what == "radar":
                sim.radar(bool(params["on"]))
            elif what == "satellite":
                if params["available"]:
                    sim.restore_satellite()
                else:
                    sim.lose_satellite()
            else:
                raise Invalid(f"unknown demo control {what!r}")
        except ValueError as e:
            raise Invalid(str(e)) from None
        store = self.store
        self._writer.fire(
            lambda: store.record_action(
                author=author, action=f"sim.{what}", role=role, value=params, remote_addr=remote,
                t=self._clock(),
            )
        )  # fmt: skip
        truth = sim.status()
        if isinstance(result, dict) and isinstance(result.get("arrive_t"), int | float):
            # simulated seconds -> wall clock, at the pace the simulator is served
            left = max(0.0, (result["arrive_t"] - truth["t"]) / self._sim_speed)
            result = result | {
                "arrive_in_s": round(left, 3),
                "arrive_at": iso(self._clock() + left),
            }
        return {"ok": True, "result": result, "truth": truth}

    def _sim_status(self) -> dict[str, Any]:
        """The simulator's truth for /status, with when (wall clock) a drive arrives."""
        truth = self.simulator.status()
        until = truth.get("driving_until")
        arrive = None
        if isinstance(until, int | float) and isinstance(truth.get("t"), int | float):
            arrive = self._clock() + max(0.0, (until - truth["t"]) / self._sim_speed)
        return {"scenario": self.simulate, "truth": truth, "arrive_at": arrive}

    # ------------------------------------------------------------------------ metrics

    def metrics_text(self, *, full: bool = True) -> str:
        """Prometheus text. Without `full` (an anonymous scrape) only the process's own
        counters: nothing that names a source or an output, and not the heading's mode."""
        lines: list[str] = []

        def metric(name: str, kind: str, help_: str, samples: list[tuple[str, float]]) -> None:
            lines.append(f"# HELP satcompass_{name} {help_}")
            lines.append(f"# TYPE satcompass_{name} {kind}")
            for labels, v in samples:
                lines.append(f"satcompass_{name}{labels} {v}")

        def lbl(**kv: str) -> str:
            inner = ",".join(f'{k}="{_esc(v)}"' for k, v in kv.items())
            return "{" + inner + "}"

        health = [(s.name, s.health()) for s in self.sources] if full else []
        metric("source_up", "gauge", "1 when the source's link is up",
               [(lbl(source=n), 1.0 if h.get("state") == "up" else 0.0) for n, h in health])  # fmt: skip
        metric("source_rate_per_second", "gauge", "sentences per second (sliding)",
               [(lbl(source=n), float(h.get("rate_per_s") or 0.0)) for n, h in health])  # fmt: skip
        metric("source_accepted_total", "counter", "sentences accepted",
               [(lbl(source=n), float(h.get("accepted") or 0)) for n, h in health])  # fmt: skip
        rejected = []
        for n, h in health:
            for reason, count in (h.get("rejected") or {}).items():
                rejected.append((lbl(source=n, reason=reason), float(count)))
        metric("source_rejected_total", "counter", "lines rejected, by reason", rejected)
        metric("source_no_data_total", "counter", "null sentences (well-formed, no data), not malformed",
               [(lbl(source=n), float(h.get("no_data") or 0)) for n, h in health])  # fmt: skip
        metric("source_not_decoded_total", "counter", "well-formed sentences of a type not decoded",
               [(lbl(source=n), float(h.get("ignored") or 0)) for n, h in health])  # fmt: skip
        st = self.engine.snapshot()
        metric("engine_sentences_total", "counter", "sentences fed to the engine",
               [("", float(st.counts.get("sentences", 0)))])  # fmt: skip
        metric("engine_gate_total", "counter", "ACU samples blocked, by gate",
               [(lbl(gate=g), float(c)) for g, c in st.gate_counts.items()])  # fmt: skip
        lat = sorted(self._latency_ns)
        if lat:
            q = [(0.5, lat[len(lat) // 2]), (0.99, lat[min(len(lat) - 1, int(len(lat) * 0.99))])]
            metric("engine_latency_seconds", "summary",
                   "time from a framed line to its events handled (last 4096 lines)",
                   [(lbl(quantile=str(k)), v / 1e9) for k, v in q])  # fmt: skip
        metric("engine_errors_total", "counter", "engine exceptions (should stay 0)",
               [("", float(self._engine_errors))])  # fmt: skip
        metric("stream_clients", "gauge", "live stream clients", [("", float(self.hub.clients))])
        metric("stream_dropped_clients_total", "counter", "stream clients dropped as too slow",
               [("", float(self.hub.dropped_clients))])  # fmt: skip
        metric("store_failures_total", "counter", "failed store writes",
               [("", float(self._writer.failures))])  # fmt: skip
        if not full:
            return "\n".join(lines) + "\n"
        metric("output_sentences_total", "counter", "sentences sent, per output",
               [(lbl(output=o.name), float(o.health.sent_sentences)) for o in self.outputs])  # fmt: skip
        mode = self.heading()["mode"]
        metric("heading_mode", "gauge", "1 for the current output mode",
               [(lbl(mode=m), 1.0 if m == mode else 0.0) for m in "AEMV"])  # fmt: skip
        return "\n".join(lines) + "\n"


def _inputs_of(p: Proposal) -> CorrectionInputs | None:
    """The engine's inputs of a stored proposal (schema 3 keeps them whole); None for a row
    without them (an older row, or one this program's inputs no longer fit)."""
    d = p.inputs
    if not d:
        return None
    try:
        results = tuple(
            Result(**{f.name: r[f.name] for f in fields(Result) if f.name in r})
            for r in d.get("results") or ()
        )
        known = {f.name for f in fields(CorrectionInputs)}
        return CorrectionInputs(
            **({k: v for k, v in d.items() if k in known} | {"results": results})
        )
    except (TypeError, ValueError, KeyError) as e:
        log.error("proposal %d: its stored inputs do not fit (%s); not restored", p.id, e)
        return None


def _esc(v: str) -> str:
    return v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
