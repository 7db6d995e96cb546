"""Per-vehicle state from the messages of a battery's vehicles (sans-I/O: time is passed in).

A vehicle is known from its first message on ``<prefix>/<vehicle>/<kind>``. It is *online*
while its ``online`` topic says so and something came from it within ``offline_after_s``; it
is *offline since T* when its ``online`` topic says ``offline`` (its Last Will, or its clean
stop) — T is when that came — or when it has been silent for ``offline_after_s`` — T is its
last message. The heading shown is the last one received, with its age; a vehicle offline
keeps its last heading on the page, marked as such, never as current.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, Final, Protocol

from app.isotime import iso

KINDS: Final = frozenset({"heading", "status", "corrections", "alarms", "actions", "online"})
EVENT_KINDS: Final = frozenset({"corrections", "alarms", "actions"})


class FleetView(Protocol):
    """What the fleet's page and JSON routes (app/web/fleet.py, app/api/fleet.py) ask of the
    fleet service (``app.state.runtime`` of ``satcompass fleet``: app/fleet/service.py)."""

    def rows(self) -> list[dict[str, Any]]:
        """One row per vehicle heard from, for the page and ``/api/v1/fleet``."""
        ...

    def health(self) -> dict[str, Any]:
        """The subscriber's state (broker, counts)."""
        ...

    def knows(self, vehicle: str) -> bool:
        """Has this vehicle been heard from?"""
        ...

    def recent(self, vehicle: str, kind: str | None, limit: int) -> list[dict[str, Any]]:
        """A vehicle's latest stored events, newest first (blocking: call it in a thread)."""
        ...


@dataclass
class Vehicle:
    name: str
    last_seen: float
    online: bool | None = None  # None: no online/offline word received yet
    offline_at: float | None = None  # when an "offline" came
    heading: dict[str, Any] | None = None  # the /heading object of its last heading message
    heading_at: float | None = None  # when that came
    status: dict[str, Any] | None = None  # the fleet status subset


@dataclass(frozen=True, slots=True)
class Message:
    """One message as the fleet keeps it: ``event`` is set for corrections/alarms/actions."""

    vehicle: str
    kind: str
    data: dict[str, Any] | str
    seq: int | None = None
    id: str | None = None


def parse(prefix: str, topic: str, payload: bytes) -> Message | None:
    """A message under ``<prefix>/<vehicle>/<kind>``, or None for anything else (counted by the
    caller): an unknown kind, a payload that is not our JSON envelope."""
    head = prefix + "/"
    if not topic.startswith(head):
        return None
    parts = topic[len(head) :].split("/")
    if len(parts) != 2 or parts[1] not in KINDS or not parts[0]:
        return None
    vehicle, kind = parts
    if kind == "online":
        word = payload.decode("utf-8", "replace").strip()
        return Message(vehicle, kind, word) if word in ("online", "offline") else None
    try:
        body = json.loads(payload)
    except ValueError:
        return None
    if not isinstance(body, dict) or not isinstance(body.get("data"), dict):
        return None
    if body.get("schema") != 1:
        return None
    seq = body.get("seq")
    if kind in EVENT_KINDS and (not isinstance(seq, int) or isinstance(seq, bool)):
        return None
    mid = body.get("id") if isinstance(body.get("id"), str) else None
    return Message(vehicle, kind, body["data"], seq if kind in EVENT_KINDS else None, mid)


class Fleet:
    def __init__(self, offline_after_s: float) -> None:
        self.offline_after_s = offline_after_s
        self.vehicles: dict[str, Vehicle] = {}
        self.ignored = 0

    def on_message(self, m: Message | None, t: float) -> None:
        if m is None:
            self.ignored += 1
            return
        v = self.vehicles.get(m.vehicle)
        if v is None:
            v = self.vehicles[m.vehicle] = Vehicle(m.vehicle, t)
        if m.kind == "online":
            v.online = m.data == "online"
            v.offline_at = None if v.online else t
            if v.online:
                v.last_seen = t
            return
        v.last_seen = t
        assert isinstance(m.data, dict)
        if m.kind == "heading":
            v.heading, v.heading_at = m.data, t
        elif m.kind == "status":
            v.status = m.data
        # corrections, alarms, actions: kept in the history (app/fleet/history.py), not here

    def rows(self, now: float) -> list[dict[str, Any]]:
        """One dict per vehicle, sorted by name, for the page and ``/api/v1/fleet``."""
        out = []
        for name in sorted(self.vehicles):
            v = self.vehicles[name]
            silent = now - v.last_seen > self.offline_after_s
            offline = v.online is False or silent
            since = v.offline_at if v.online is False and v.offline_at is not None else v.last_seen
            h = v.heading or {}
            st = v.status or {}
            heading_age = None if v.heading_at is None else max(0.0, now - v.heading_at)
            out.append(
                {
                    "vehicle": name,
                    "online": not offline,
                    "offline_since": iso(since) if offline else None,
                    "last_seen": iso(v.last_seen),
                    "heading_deg": h.get("heading_deg"),
                    "mode": h.get("mode") if not offline else "V",
                    "last_mode": h.get("mode"),
                    "reason": h.get("reason") or st.get("reason"),
                    "reason_text": h.get("reason_text") or st.get("reason_text"),
                    "uncertainty_deg": h.get("uncertainty_deg"),
                    "correction_deg": h.get("correction_deg"),
                    "heading_age_s": heading_age,
                    "last_verified": st.get("last_verified"),
                    "state": st.get("state"),
                    "step": st.get("step"),
                    "alarms": list(st.get("alarms") or []),
                }
            )
        return out
