"""The composition root: :class:`Runtime` builds the parts (the store, the engine with what
the store says was in force, the sources, the outputs, the simulator, the broker publisher,
field work), starts and stops them, and takes every framed line in (``_on_received``, or
``feed_at`` under a simulated clock) — the hot path: the line into the engine, its events to
the dispatch table (app/runtime/dispatch.py), GPS sentences passed through to the outputs that
want them. Its commands and queries are the service's (app/runtime/service.py); app/runtime's
package docstring has the theory of operation.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import importlib
import sys
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import Any

from app import auth, satellites
from app.config import MqttConfig, OutputConfig
from app.devices import Received, Source, build_sources
from app.engine import (
    CorrectionInputs,
    Engine,
    EngineConfig,
    HeadingOutput,
)
from app.engine.events import Result
from app.fieldwork import FieldWork
from app.isotime import iso
from app.outputs import CallbackTransport, Output, Transport
from app.outputs.kinds import output_transport
from app.runtime import metrics
from app.runtime.accounts import Accounts
from app.runtime.fieldwork_host import FieldWorkHost
from app.runtime.protocol import Service
from app.runtime.service import RuntimeService
from app.runtime.state import (
    _PASSTHROUGH_TYPES,
    DEVIATION_REFIT_S,
    ENGINE_TICK_S,
    _monotonic,
    _perf_counter_ns,
    log,
)
from app.store import Proposal, Store, StoreError


class Runtime(RuntimeService):
    """The runtime: build, start, stop, and the lines in. The service, the dispatch and the views
    are its bases (app/runtime/state.py lists the layers)."""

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
        self.accounts = Accounts(self.store, self.session_secret)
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
        self.fieldwork = FieldWork(FieldWorkHost(self))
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

    def _arm_ticker(self) -> None:
        """The engine's clock tick, every ENGINE_TICK_S on the runtime's loop (a timer, so a
        simulated loop drives it as it drives the outputs)."""
        if self._loop is not None and self._started:
            self._tick_timer = self._loop.call_later(ENGINE_TICK_S, self._tick)

    def metrics_text(self, *, full: bool = True) -> str:
        """Prometheus text (app/runtime/metrics.py); without ``full`` the process's counters."""
        return metrics.render(self, full=full)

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


def _is_the_faces_service(rt: Runtime) -> Service:
    return rt  # the type check: the runtime is what the faces are typed against
