"""SNMP transport: an ACU polled with SNMP GET (v1/v2c), each answer delivered as ``$PSATS``.

The library is pysnmp (7.x, its asyncio "v1arch" API: no SNMPv3 engine, one dispatcher per
session; why this one is in docs/devices.md). What the OIDs mean is the model's business
(:mod:`app.devices.acu_snmp`); this module only moves requests and answers:

* **Poll.** Every ``1 / poll_hz`` seconds one GET asks for every OID of the model. An answer
  becomes one status through the model, built into a ``$PSATS`` line and parsed back, so the
  source records, replays and feeds the engine exactly like an NMEA ACU (as the Sea Tel poll
  source does). A status the model cannot read is counted under its reason and dropped.
* **Silence.** A GET that is not answered within ``timeout_s`` counts as a timeout. No answer
  for ``no_data_timeout_s`` ends the session (NoData), and the base class reopens it at once —
  the same recycling every source gets — so an agent that restarts is back within a poll or
  two. An agent that answers with an error (a wrong community: no answer at all in v2c; an
  error status in v1) is reported in the source's health as the last error.
* **Heading out.** With a ``heading`` OID in the model and a ``write_community``, the corrected
  heading is SET there (an integer, by the model's scale); otherwise writes are counted as
  dropped, like any write to a source that cannot take one.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Mapping
from typing import Any

from pyasn1.type import univ
from pysnmp.hlapi.v1arch.asyncio import (
    CommunityData,
    SnmpDispatcher,
    UdpTransportTarget,
    get_cmd,
    set_cmd,
)
from pysnmp.proto import rfc1902

from app.devices.acu import nmea_heading
from app.devices.base import Link, LinkClosed, NoData, Role, Sink, Source
from app.devices.snmp_model import Rejected, SnmpModel
from app.nmea.build import psats
from app.nmea.parse import parse

_MP_MODEL = {"1": 0, "2c": 1}


def _value(v: object) -> object:
    """A pysnmp value -> int, bytes, or None for 'no such object / instance, end of view'."""
    if isinstance(v, univ.Integer):  # Integer32, Gauge32, Counter32, Unsigned32, TimeTicks
        return int(v)
    if isinstance(v, univ.OctetString):  # OctetString, IpAddress, Opaque
        return v.asOctets()
    return None  # Null, NoSuchObject, NoSuchInstance, EndOfMibView, anything else


class _SnmpLink(Link):
    """One session: a dispatcher and a target. Bytes are not its unit; the source polls it."""

    def __init__(self, dispatcher: SnmpDispatcher, target: UdpTransportTarget) -> None:
        self.dispatcher = dispatcher
        self.target = target
        self.closed = False

    async def pump(self, on_data: Any, no_data_timeout_s: float) -> None:  # pragma: no cover
        raise LinkClosed("an SNMP link is polled, not pumped")

    async def write(self, data: bytes) -> None:  # pragma: no cover - writes go through SET
        raise ConnectionError("an SNMP link takes SET requests, not bytes")

    async def close(self) -> None:
        if not self.closed:
            self.closed = True
            with contextlib.suppress(Exception):
                self.dispatcher.transport_dispatcher.close_dispatcher()


class SnmpSource(Source):
    """An ACU behind an SNMP agent (UDP, ``host``:``port``)."""

    kind = "snmp"

    def __init__(
        self,
        name: str,
        role: Role | None,
        sink: Sink,
        *,
        model: SnmpModel,
        host: str,
        port: int = 161,
        community: str = "public",
        write_community: str | None = None,
        version: str = "2c",
        poll_hz: float = 1.0,
        timeout_s: float = 1.0,
        lock_threshold: float | None = None,
        **kw: Any,
    ) -> None:
        super().__init__(name, role, sink, **kw)
        if version not in _MP_MODEL:
            raise ValueError(f"SNMP version {version!r} is not one of 1, 2c")
        if not poll_hz > 0:
            raise ValueError(f"poll_hz {poll_hz!r} must be > 0")
        if "lock" not in model.fields and lock_threshold is None:
            raise ValueError(f"model {model.name!r} has no lock OID: give lock_threshold")
        self.model = model
        self.host = host
        self.port = port
        self.community = community
        self.write_community = write_community
        self.mp_model = _MP_MODEL[version]
        self.poll_hz = poll_hz
        self.timeout_s = timeout_s
        self.lock_threshold = lock_threshold
        self.replies = 0
        self.timeouts = 0
        self._read_auth = CommunityData(community, mpModel=self.mp_model)
        self._write_auth = (
            None
            if write_community is None
            else CommunityData(write_community, mpModel=self.mp_model)
        )
        self._oids = model.read_oids
        self._request = [(oid, univ.Null("")) for oid in self._oids]
        self._health.detail.update(
            {
                "address": f"{host}:{port}",
                "model": model.name,
                "poll_hz": poll_hz,
                "replies": 0,
                "timeouts": 0,
            }
        )

    async def _open(self) -> Link:
        dispatcher = SnmpDispatcher()
        try:
            target = await UdpTransportTarget.create(
                (self.host, self.port), timeout=self.timeout_s, retries=0
            )
        except Exception as e:  # pysnmp wraps resolver failures in its own error
            dispatcher.transport_dispatcher.close_dispatcher()
            raise OSError(f"cannot resolve {self.host}:{self.port}: {e}") from None
        return _SnmpLink(dispatcher, target)

    async def _session(self, link: Link) -> None:
        assert isinstance(link, _SnmpLink)
        loop = asyncio.get_running_loop()
        period = 1.0 / self.poll_hz
        last_answer = loop.time()
        next_cycle = loop.time()
        while True:
            answered = await self._poll_once(link)
            now = loop.time()
            if answered:
                last_answer = now
            elif self.no_data_timeout_s > 0 and now - last_answer >= self.no_data_timeout_s:
                raise NoData(f"no SNMP answer for {self.no_data_timeout_s:g} s")
            next_cycle += period
            delay = next_cycle - loop.time()
            if delay < 0:  # slow answers: do not try to catch up
                next_cycle = loop.time()
                delay = 0
            await asyncio.sleep(delay)

    async def _poll_once(self, link: _SnmpLink) -> bool:
        """One GET; True if the agent answered (whatever it said)."""
        h = self._health
        auth = self._read_auth
        try:
            async with asyncio.timeout(self.timeout_s + 1.0):
                err, status, index, binds = await get_cmd(
                    link.dispatcher, auth, link.target, *self._request
                )
        except TimeoutError:
            err, status, index, binds = "request timed out", 0, 0, ()
        if err:
            self.timeouts += 1
            h.detail["timeouts"] = self.timeouts
            h.error(f"snmp: {err}")
            return False
        self.replies += 1
        self._got_data = True
        h.detail["replies"] = self.replies
        if int(status):
            bad = self._oids[int(index) - 1] if 0 < int(index) <= len(self._oids) else "?"
            h.rejected["snmp.error_status"] = h.rejected.get("snmp.error_status", 0) + 1
            h.error(f"snmp: agent says {status.prettyPrint()} at {bad}")
            return True
        values: dict[str, object] = {}
        for oid, value in binds:
            values[str(oid)] = _value(value)
        self._status(values)
        return True

    def _status(self, values: Mapping[str, object]) -> None:
        h = self._health
        status = self.model.status(values, self.lock_threshold)
        if isinstance(status, Rejected):
            h.rejected[status.reason] = h.rejected.get(status.reason, 0) + 1
            h.error(f"snmp: {status.detail}")
            return
        try:
            line = psats(status)
        except ValueError as e:
            h.rejected["snmp.value"] = h.rejected.get("snmp.value", 0) + 1
            h.error(f"snmp: status not representable: {e}")
            return
        self._deliver(line, parse(line))

    def _on_data(self, data: bytes, key: str) -> None:  # pragma: no cover - polled, not pumped
        pass

    async def write(self, data: bytes) -> bool:
        """The runtime's HDT/THS bytes, translated: the heading goes out as a SET."""
        heading = nmea_heading(data)
        if heading is None:
            self._health.writes_dropped += 1
            return False
        return await self.write_heading(heading, data)

    async def write_heading(self, heading_deg: float, nmea: bytes) -> bool:
        """SET the model's heading OID (needs ``write_community``); False if it cannot."""
        h = self._health
        link = self._link
        value = self.model.heading_value(heading_deg)  # None: the model has no heading OID
        fm = self.model.heading
        auth = self._write_auth
        if not isinstance(link, _SnmpLink) or value is None or fm is None or auth is None:
            h.writes_dropped += 1
            return False
        t0 = time.monotonic()
        try:
            async with asyncio.timeout(self.timeout_s + 1.0):
                err, status, _, _ = await set_cmd(
                    link.dispatcher, auth, link.target, (fm.oid, rfc1902.Integer(value))
                )
        except TimeoutError:
            err, status = "request timed out", 0
        if err or int(status):
            h.writes_dropped += 1
            h.error(f"snmp set: {err or status.prettyPrint()} after {time.monotonic() - t0:.1f} s")
            return False
        h.bytes_out += 1
        return True
