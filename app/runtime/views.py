"""The typed pictures the faces get (app/runtime/models.py): the heading as sent now, with the
engine's position and step from a snapshot at most ``POSITION_CACHE_S`` old; the stored rows;
the store writer's health; the events the stream clients get for a proposal or a correction."""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from app import geodesy
from app.engine import HeadingOutput
from app.engine.evidence import reason_text
from app.isotime import iso
from app.runtime.models import (
    Heading,
    HeadingPosition,
    Row,
    Simulate,
    Snapshot,
    Status,
    StoreHealth,
)
from app.runtime.state import POSITION_CACHE_S, RuntimeState


class Views(RuntimeState):
    """The pictures the service gives: the heading, the stored rows, the store's health."""

    def _position_and_step(self) -> tuple[HeadingPosition | None, str]:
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
        pos: HeadingPosition = {
            "lat": p["lat"],
            "lon": p["lon"],
            "alt_m": p["alt_m"],
            "sog_kn": p.get("sog_kn"),
            "age_s": max(0.0, now - p["t"]),
        }
        return pos, step

    def _heading_dict(self, h: HeadingOutput | None) -> Heading:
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

    def _applied_dict(self, applied: Snapshot | None) -> Snapshot | None:
        """The engine's applied correction; a restored one also says where it came from
        (``restored_from``: the audit trail's provenance of it)."""
        r = self._restored
        if applied is None or r is None or applied.get("source") != "restored":
            return applied
        if applied.get("id") != r["correction_id"]:
            return applied
        return applied | {"restored_from": r | {"applied_at": iso(r["applied_at"])}}

    def _sim_status(self) -> Simulate:
        """The simulator's truth for /status, with when (wall clock) a drive arrives."""
        assert self.simulator is not None
        truth = self.simulator.status()
        until = truth.get("driving_until")
        arrive = None
        if isinstance(until, int | float) and isinstance(truth.get("t"), int | float):
            arrive = self._clock() + max(0.0, (until - truth["t"]) / self._sim_speed)
        return {"scenario": self.simulate, "truth": truth, "arrive_at": arrive}

    def _store_health(self) -> StoreHealth:
        w = self._writer
        return {
            "ok": w.healthy,
            "pending_writes": w.pending,
            "failures": w.failures,
            "last_error": w.last_error,
            "last_error_t": iso(w.last_error_t),
        }

    def _proposal_event(self, pid: int, value: float, status: str, ev: Any) -> dict[str, Any]:
        out: dict[str, Any] = {"id": pid, "value_deg": value, "status": status, "t": iso(ev.t)}
        for k in ("reason", "author", "source"):
            if hasattr(ev, k):
                out[k] = getattr(ev, k)
        inputs = getattr(ev, "inputs", None)
        if inputs is not None:
            out["inputs"] = inputs.as_dict()
        return out

    def _row(self, p: Any) -> Row:
        d = asdict(p)
        for k in ("t", "decided_at", "created_at"):
            if k in d and isinstance(d[k], float):
                d[k + "_iso"] = iso(d[k])
        return d

    def heading(self) -> Heading:
        h = self._heading
        d = self._heading_dict(h)
        # a heading older than the compass timeout is no heading (the engine's tick says so
        # too, within a second; this answers exactly)
        if (
            h is not None
            and d["age_s"] is not None
            and (d["age_s"] > self.engine.config.compass_timeout_s)
        ):
            d["heading_deg"] = d["heading_raw_deg"] = None
            d["mode"], d["uncertainty_deg"] = "V", None
            d["reason"], d["reason_text"] = "invalid", reason_text("invalid", None)
        return d

    def status(self) -> Status:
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
