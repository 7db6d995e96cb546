"""The service: the commands and queries both faces call, each answering a typed shape
(app/runtime/models.py; :class:`app.runtime.protocol.Service` is what the faces see).

Queries read the engine's snapshot and the store (on the caller's thread: the faces call the
store-reading ones from a worker thread). Commands change the engine on the loop, then wait for
their record to commit on the writer thread: an operator action's answer is its durable record.
Refusals are errors of the one tree (app/errors.py): Invalid naming the field, Conflict with
the engine's state, NotFound, Unavailable when the store failed.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from typing import Any, cast

from app import auth, satellites
from app.broadcast import Hub, Subscription
from app.config import setting_range_problem
from app.engine import (
    Accept,
    AckAlarm,
    ActionError,
    Clear,
    EngineConfig,
    Event,
    OperatorAction,
    Override,
    Reject,
)
from app.engine.deviation import DeviationCurve
from app.engine.deviation import fit as fit_deviation
from app.errors import Conflict, Invalid, NotFound, Unavailable, store_unavailable
from app.isotime import iso
from app.runtime.dispatch import Dispatch
from app.runtime.models import (
    ActionAnswer,
    Deviation,
    DeviationReset,
    Page,
    Ready,
    Row,
    Settings,
    SimAnswer,
    Snapshot,
)
from app.runtime.state import DEVIATION_MODEL, DEVIATION_SIGN
from app.store import MAX_PAGE_SIZE, Action, DeviationSample, StoreError


class RuntimeService(Dispatch):
    """The faces' commands and queries (see the module docstring)."""

    def ready(self) -> tuple[bool, Ready]:
        ok = self._started and self.engine is not None and self._writer.healthy
        return ok, {"engine": self.engine is not None, "store": self._store_health()}

    def corrections(
        self,
        *,
        limit: int = 50,
        offset: int = 0,
        since: float | None = None,
        until: float | None = None,
        status: str | None = None,
    ) -> Page:
        try:
            items = self.store.list_proposals(
                limit=limit, offset=offset, since_t=since, until_t=until, status=status
            )
            total = self.store.count_proposals(since_t=since, until_t=until, status=status)
        except StoreError as e:
            raise store_unavailable(e) from None
        return {"items": [self._row(p) for p in items], "total": total}

    def correction(self, correction_id: int) -> Row | None:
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
    ) -> Page:
        try:
            items = self.store.list_actions(
                limit=limit, offset=offset, since_t=since, until_t=until
            )
            total = self.store.count_actions(since_t=since, until_t=until)
        except StoreError as e:
            raise store_unavailable(e) from None
        return {"items": [self._row(a) for a in items], "total": total}

    def satellites(self) -> list[Snapshot]:
        return [s.as_dict() for s in satellites.CATALOG]

    def settings(self) -> Settings:
        e = self.engine
        return {
            "satellite": e.satellite.as_dict(),
            "method": e.method,
            "approval": e.approval,
            "thresholds": e.config.as_dict(),
        }

    def deviation(self, step_deg: float = 5.0) -> Deviation:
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
        return cast(Deviation, out)  # the fit's own fields, then the ones added here

    @property
    def simulating(self) -> bool:
        """The demo controls exist (simulate mode, once started)."""
        return self.simulator is not None

    def sim_status(self) -> Snapshot:
        """The simulator's truth (simulate mode only)."""
        sim = self.simulator
        if sim is None:
            raise NotFound("the demo controls exist only in simulate mode")
        status: Snapshot = sim.status()
        return status

    def subscribe(self, kinds: list[str] | None = None) -> Subscription:
        sub = self.hub.subscribe(kinds)
        # a new client starts with the current picture, not a blank until the next change
        sub._offer("status", cast(dict[str, Any], self.status()), True)
        sub._offer("heading", cast(dict[str, Any], self.heading()), True)
        return sub

    def monitor(self, source_name: str) -> Subscription:
        if source_name not in {s.name for s in self.sources}:
            raise NotFound(f"no source named {source_name!r}")
        hub = self._monitor_hubs.setdefault(source_name, Hub())
        return hub.subscribe()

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
    ) -> ActionAnswer:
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
    ) -> ActionAnswer:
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
    ) -> ActionAnswer:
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
    ) -> ActionAnswer:
        if not (math.isfinite(value_deg) and -180.0 < value_deg <= 180.0):
            raise Invalid("value_deg must be in (-180, 180]", field="value_deg")
        return await self._act(
            Override(value_deg, author, reason), author=author, remote=remote, name="override",
            value=value_deg, reason=reason, role=role,
        )  # fmt: skip

    async def clear(
        self, author: str, reason: str | None, remote: str | None, role: str | None = None
    ) -> ActionAnswer:
        return await self._act(
            Clear(author, reason), author=author, remote=remote, name="clear", reason=reason,
            role=role,
        )  # fmt: skip

    async def ack_alarm(
        self, alarm: str, author: str, remote: str | None, role: str | None = None
    ) -> ActionAnswer:
        return await self._act(
            AckAlarm(alarm, author), author=author, remote=remote, name="ack_alarm", target=alarm,
            role=role,
        )  # fmt: skip

    async def put_settings(
        self, changes: dict[str, Any], author: str, remote: str | None, role: str | None = None
    ) -> Settings:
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
    ) -> SimAnswer:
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

    async def deviation_reset(
        self, reason: str, author: str, remote: str | None, role: str | None = None
    ) -> DeviationReset:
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
