"""This vehicle's state to an MQTT broker, for a battery's command post (docs/fleet.md).

Theory of operation
-------------------
One asyncio task keeps one connection to the broker (aiomqtt over paho-mqtt), reconnecting with
the device sources' backoff. Nothing on the heading path waits for it: the engine, the NMEA
outputs and the console never call into this module; it reads what they already made.

Topics, under ``<prefix>/<vehicle>/``:

==============  ===  ========  ============================================================
topic           QoS  retained  what, when
==============  ===  ========  ============================================================
``heading``     0    no        the ``/api/v1/heading`` object, at ``heading_hz`` (1 Hz)
``status``      1    yes       the fleet subset of ``/api/v1/status`` (:func:`fleet_status`),
                               when it changed (checked every second)
``corrections`` 1    yes       a correction's ``/api/v1/corrections/{id}`` row, on each change
``alarms``      1    yes       an alarm row (raised, acknowledged)
``actions``     1    yes       an operator action's ``/api/v1/actions`` row
``online``      1    yes       ``online`` on connect; the broker's Last Will says ``offline``
==============  ===  ========  ============================================================

Every payload is one JSON object: ``{"schema": 1, "vehicle": ..., "kind": ..., "sent": ISO,
"data": {...}}``; the three event topics add ``"id"`` (``<vehicle>/<seq>``, stable) and
``"seq"`` (an integer that only grows), so a consumer that gets one twice drops it.

**Store and forward, without a second copy.** Every correction change, alarm and operator action
is already written to the store's audit trail in the same transaction as the row itself (that
is what makes an operator's action *acknowledged*). The audit id is the event's ``seq``. The
publisher keeps one number durably, its *cursor*: the last ``seq`` the broker acknowledged
(PUBACK). It publishes every audit entry after the cursor, oldest first, one at a time, and
moves the cursor only after the broker's PUBACK — so a broker that is away for minutes, a
publisher killed in the middle, or a restart lose nothing: the entries are still in the store,
after the cursor. Delivery is at least once (a PUBACK lost with the link resends that entry);
the stable id makes that harmless. The backlog is bounded: with more than ``max_backlog``
entries after the cursor, the oldest are skipped (counted in ``health()["skipped"]`` and in the
``status`` payload), and stay in this vehicle's store and REST API.

The cursor is a small JSON file beside the database (written atomically: temporary file,
fsync, rename), not a table in it: a store row would write an audit entry of its own and
publish itself forever.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import ssl
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Final

import aiomqtt

from app.config import MqttConfig
from app.devices.base import Backoff
from app.isotime import iso
from app.store import Store

log = logging.getLogger("satcompass.mqtt")

SCHEMA: Final = 1
EVENT_TOPICS: Final = {"proposal.": "corrections", "alarm.": "alarms", "action.": "actions"}
_BATCH = 100
_POLL_S = 0.25  # how often the store is asked for new entries while the backlog is empty
_PUBACK_TIMEOUT_S = 15.0


def envelope(vehicle: str, kind: str, data: Mapping[str, Any], **extra: Any) -> bytes:
    body = {"schema": SCHEMA, "vehicle": vehicle, "kind": kind, **extra, "sent": iso(time.time())}
    body["data"] = data
    return json.dumps(body, separators=(",", ":"), allow_nan=False).encode()


def fleet_status(st: Mapping[str, Any]) -> dict[str, Any]:
    """The part of ``/api/v1/status`` a command post needs, with the same names; only what
    changes with the vehicle's situation (no counters, no ages), so "changed" means something."""
    h = st.get("heading") or {}
    applied = st.get("applied") or None
    unc = h.get("uncertainty_deg")
    return {
        "mode": h.get("mode"),
        "reason": h.get("reason"),
        "reason_text": h.get("reason_text"),
        "uncertainty_deg": None if unc is None else round(float(unc), 2),
        "state": st.get("state"),
        "step": st.get("step"),
        "blocking": st.get("blocking"),
        "applied": None
        if applied is None
        else {
            "id": applied.get("id"),
            "value_deg": applied.get("value_deg"),
            "source": applied.get("source"),
            "t_applied": iso(applied.get("t_applied")),
            "t_verified": iso(applied.get("t_verified")),
            "stale": applied.get("stale"),
        },
        "last_verified": iso(applied.get("t_verified")) if applied else None,
        "alarms": [
            {k: a.get(k) for k in ("alarm", "message", "t", "latched") if k in a}
            for a in st.get("alarms") or []
        ],
        "satellite": st.get("satellite"),
        "approval": st.get("approval"),
        "proposal": None if not st.get("proposal") else {"id": st["proposal"].get("id")},
    }


def client(cfg: MqttConfig, *, identifier: str, clean_session: bool | None = None,
           will: aiomqtt.Will | None = None) -> aiomqtt.Client:  # fmt: skip
    """An aiomqtt client for the configured broker: credentials, TLS (the broker's certificate
    checked against ``ca_file``, a client certificate if configured), keepalive. The vehicle's
    publisher and the fleet view's subscriber both connect through this."""
    tls: ssl.SSLContext | None = None
    if cfg.tls:
        tls = ssl.create_default_context(cafile=cfg.ca_file)
        if cfg.cert_file is not None:
            tls.load_cert_chain(cfg.cert_file, cfg.key_file)
    return aiomqtt.Client(
        cfg.host,
        cfg.port,
        username=cfg.username,
        password=cfg.password,
        identifier=identifier,
        clean_session=clean_session,
        keepalive=cfg.keepalive_s,
        timeout=10.0,
        tls_context=tls,
        will=will,
    )


class Cursor:
    """The last seq the broker acknowledged, kept in a small file (atomic replace)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.value: int | None = None
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            if isinstance(data.get("seq"), int):
                self.value = data["seq"]
        except (OSError, ValueError, AttributeError):
            self.value = None  # first start (or an unreadable file: start from the backlog)

    def save(self, seq: int) -> None:
        tmp = self.path.with_name(self.path.name + ".tmp")
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump({"seq": seq, "saved": iso(time.time())}, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)
        self.value = seq


class MqttPublisher:
    """See the module docstring. ``start()`` in the running loop, ``await stop()`` to end."""

    def __init__(
        self,
        cfg: MqttConfig,
        *,
        store: Store,
        cursor_path: Path,
        heading: Callable[[], Mapping[str, Any]],
        status: Callable[[], Mapping[str, Any]],
        row: Callable[[Any], dict[str, Any]],
    ) -> None:
        self.cfg = cfg
        self.store = store
        self.cursor = Cursor(cursor_path)
        self._heading = heading
        self._status = status
        self._row = row
        self.base = f"{cfg.prefix}/{cfg.vehicle}"
        self.backoff = Backoff()
        self.state = "connecting"
        self.since = time.time()
        self.last_error: str | None = None
        self.published: dict[str, int] = {}
        self.skipped = 0
        self.backlog = 0
        self.connects = 0
        self._task: asyncio.Task[None] | None = None
        self._last_status: dict[str, Any] | None = None

    # ---------------------------------------------------------------------------------- life

    def start(self) -> None:
        if self._task is None:
            self._task = asyncio.get_running_loop().create_task(self._run(), name="mqtt")

    async def stop(self) -> None:
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        self._set("stopped")

    def health(self) -> dict[str, Any]:
        return {
            "broker": f"{self.cfg.host}:{self.cfg.port}",
            "tls": self.cfg.tls,
            "topic": self.base,
            "state": self.state,
            "since": iso(self.since),
            "last_error": self.last_error,
            "connects": self.connects,
            "published": dict(self.published),
            "cursor": self.cursor.value,
            "backlog": self.backlog,
            "skipped": self.skipped,
        }

    def _set(self, state: str) -> None:
        if state != self.state:
            self.state, self.since = state, time.time()

    # ------------------------------------------------------------------------------ session

    def _client(self) -> aiomqtt.Client:
        return client(
            self.cfg,
            identifier=self.cfg.client_id or f"satcompass-{self.cfg.vehicle}",
            will=aiomqtt.Will(f"{self.base}/online", b"offline", qos=1, retain=True),
        )

    async def _run(self) -> None:
        while True:
            self._set("connecting")
            try:
                async with self._client() as client:
                    self.connects += 1
                    await client.publish(f"{self.base}/online", b"online", qos=1, retain=True)
                    self._set("up")
                    self.last_error = None
                    self.backoff.reset()
                    self._last_status = None  # a fresh session gets the status again
                    try:
                        await asyncio.gather(
                            self._events(client), self._headings(client), self._statuses(client)
                        )
                    except asyncio.CancelledError:
                        # a clean stop disconnects cleanly, and the broker sends the Last Will
                        # only for a connection that was lost: say it ourselves
                        with contextlib.suppress(Exception):
                            await asyncio.wait_for(
                                client.publish(
                                    f"{self.base}/online", b"offline", qos=1, retain=True
                                ),
                                2.0,
                            )
                        raise
            except asyncio.CancelledError:
                raise
            except (aiomqtt.MqttError, OSError, ssl.SSLError, ValueError) as e:
                self.last_error = str(e) or type(e).__name__
            except Exception as e:  # a defect: logged, and the publisher carries on
                log.exception("mqtt publisher failed")
                self.last_error = f"internal: {e!r}"
            self._set("down")
            await asyncio.sleep(self.backoff.next_delay())

    async def _publish(self, client: aiomqtt.Client, kind: str, payload: bytes, qos: int,
                       retain: bool) -> None:  # fmt: skip
        await client.publish(
            f"{self.base}/{kind}", payload, qos=qos, retain=retain,
            timeout=_PUBACK_TIMEOUT_S if qos else None,
        )  # fmt: skip
        self.published[kind] = self.published.get(kind, 0) + 1

    async def _headings(self, client: aiomqtt.Client) -> None:
        period = 1.0 / self.cfg.heading_hz
        while True:
            payload = envelope(self.cfg.vehicle, "heading", self._heading())
            await self._publish(client, "heading", payload, qos=0, retain=False)
            await asyncio.sleep(period)

    async def _statuses(self, client: aiomqtt.Client) -> None:
        while True:
            st = fleet_status(self._status()) | {"outbox": {"skipped": self.skipped}}
            if st != self._last_status:
                payload = envelope(self.cfg.vehicle, "status", st)
                await self._publish(client, "status", payload, qos=1, retain=True)
                self._last_status = st
            await asyncio.sleep(1.0)

    async def _events(self, client: aiomqtt.Client) -> None:
        """The outbox: audit entries after the cursor, oldest first, each acknowledged."""
        prefixes = tuple(EVENT_TOPICS)
        while True:
            batch = await asyncio.to_thread(self._next_batch, prefixes)
            if not batch:
                await asyncio.sleep(_POLL_S)
                continue
            for seq, kind, data in batch:
                if data is not None:
                    payload = envelope(
                        self.cfg.vehicle, kind, data, id=f"{self.cfg.vehicle}/{seq}", seq=seq
                    )
                    await self._publish(client, kind, payload, qos=1, retain=True)
                await asyncio.to_thread(self.cursor.save, seq)
                self.backlog = max(0, self.backlog - 1)

    def _next_batch(
        self, prefixes: tuple[str, ...]
    ) -> list[tuple[int, str, dict[str, Any] | None]]:
        """(seq, topic kind, REST row or None when its row is gone) of the next entries."""
        newest = self.store.max_audit_id()
        after = self.cursor.value
        if after is None or newest - after > self.cfg.max_backlog:
            start = max(0, newest - self.cfg.max_backlog)
            if after is not None:
                self.skipped += start - after
            after = start
            self.cursor.save(after)
        entries = self.store.audit_after(after, prefixes, limit=_BATCH)
        if not entries:
            if newest > after:  # only entries of other kinds since: move past them
                self.cursor.save(newest)
            self.backlog = 0
            return []
        self.backlog = len(entries) if len(entries) < _BATCH else newest - after
        out: list[tuple[int, str, dict[str, Any] | None]] = []
        for e in entries:
            prefix = next(p for p in prefixes if e.what.startswith(p))
            kind = EVENT_TOPICS[prefix]
            out.append((e.id, kind, self._event_row(kind, e.what, e.target)))
        return out

    def _event_row(self, kind: str, what: str, target: str | None) -> dict[str, Any] | None:
        if target is None or not target.isdigit():
            return None
        row_id = int(target)
        obj: Any
        if kind == "corrections":
            obj = self.store.get_proposal(row_id)
        elif kind == "alarms":
            obj = self.store.get_alarm(row_id)
        else:
            obj = self.store.get_action(row_id)
        if obj is None:
            return None
        return self._row(obj) | {"event": what}
