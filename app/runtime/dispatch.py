"""Dispatch: event type → store, outputs and hub, as a table (:data:`ON_EVENT`).

A heading (one per compass sample) goes to every output and, when a stream client takes it, to
the hub, then to the heading listeners; it does not go through the table. Every other event
marks the status changed, goes to the event listeners, then to its handler in the table:
proposals, corrections, alarms and operator actions are queued for the store (or, inside an
operator's action, collected to commit with its record) and published to the hub. A
satellite-verified correction is also a deviation sample, and the curve is refitted after it
on the writer thread and handed back on the loop.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
from collections.abc import Callable, Mapping
from dataclasses import asdict
from typing import Any, Final

from app.engine import (
    AlarmCleared,
    AlarmRaised,
    CorrectionApplied,
    CorrectionConfirmed,
    CorrectionInputs,
    CorrectionProposed,
    CorrectionRejected,
    Event,
    HeadingOutput,
    OperatorActionEvent,
    StateChanged,
)
from app.engine.deviation import DeviationCurve
from app.engine.deviation import fit as fit_deviation
from app.isotime import iso
from app.outputs import (
    Output,
)
from app.runtime.state import (
    DEVIATION_MAX_SAMPLES,
    OUTPUT_TIMER_SLACK_S,
    STATUS_MIN_INTERVAL_S,
    log,
)
from app.runtime.views import Views
from app.store import MAX_PAGE_SIZE, DeviationSample


class Dispatch(Views):
    """What the runtime does with the engine's events: the table :data:`ON_EVENT`, the store
    writes they call for, the deviation samples and refits, and the output and status timers."""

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
        on = ON_EVENT.get(type(ev))  # StateChanged: the status only
        if on is not None:
            on(self, ev)

    # ---------------------------------------------------------------- one handler per event

    def _on_proposed(self, ev: CorrectionProposed) -> None:
        self._persist_proposal(ev.id, ev.t, ev.value_deg, "proposed", ev.reason, ev.inputs)
        self.hub.publish("proposal", self._proposal_event(ev.id, ev.value_deg, "proposed", ev))

    def _on_applied(self, ev: CorrectionApplied) -> None:
        self._persist_applied(ev)
        if ev.source == "satellite" and ev.inputs is not None:
            self._deviation_sample(ev.id, ev.t, ev.inputs.compass_deg, ev.value_deg)
        self.hub.publish("correction", self._proposal_event(ev.id, ev.value_deg, "applied", ev))

    def _on_rejected(self, ev: CorrectionRejected) -> None:
        status = "rejected" if ev.author != "engine" else "superseded"
        store = self.store
        self._persist(
            lambda: store.update_proposal(ev.id, status=status, by=ev.author, reason=ev.reason)
        )
        self.hub.publish("correction", self._proposal_event(ev.id, ev.value_deg, status, ev))

    def _on_confirmed(self, ev: CorrectionConfirmed) -> None:
        self._deviation_sample(ev.id, ev.t, ev.inputs.compass_deg, ev.measured_deg)
        self.hub.publish("correction", self._proposal_event(ev.id, ev.value_deg, "confirmed", ev))

    def _on_alarm_raised(self, ev: AlarmRaised) -> None:
        store = self.store
        self._persist(lambda: store.add_alarm(t=ev.t, kind=ev.alarm, message=ev.message))
        self.hub.publish(
            "alarm",
            {"alarm": ev.alarm, "message": ev.message, "latched": ev.latched, "t": iso(ev.t)},
        )

    def _on_alarm_cleared(self, ev: AlarmCleared) -> None:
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

    def _on_action(self, ev: OperatorActionEvent) -> None:
        self.hub.publish("action", {k: v for k, v in asdict(ev).items()} | {"t": iso(ev.t)})

    # ---------------------------------------------------------------- the store's writes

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


# event type → what the runtime does with it (after the status is marked changed and the event
# listeners have seen it). A HeadingOutput is handled before the table (one per compass sample);
# StateChanged changes the status only.
ON_EVENT: Final[Mapping[type, Callable[[Dispatch, Any], None]]] = {
    CorrectionProposed: Dispatch._on_proposed,
    CorrectionApplied: Dispatch._on_applied,
    CorrectionRejected: Dispatch._on_rejected,
    CorrectionConfirmed: Dispatch._on_confirmed,
    AlarmRaised: Dispatch._on_alarm_raised,
    AlarmCleared: Dispatch._on_alarm_cleared,
    OperatorActionEvent: Dispatch._on_action,
    StateChanged: lambda rt, ev: None,
}
