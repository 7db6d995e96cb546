"""Poll-based ACU sources: an ACU that answers requests instead of streaming ``$PSATS``.

The protocol itself (what to send, how to read the replies) is a sans-I/O class in its own
module (``acu_seatel.py`` for Sea Tel DAC); adding another ACU is that module, one line in
:data:`POLL_PROTOCOLS`, and its kind declared here as ``SEATEL_DRIVER`` is (a configuration
model and a :class:`~app.devices.driver.Driver`) with its line in ``DRIVERS``.
:class:`PollSource` runs any of them over a serial port or a TCP connection: each poll cycle sends the protocol's requests one at a time (waiting for a reply,
at most ``reply_timeout_s``), turns each completed status into a ``$PSATS`` line (so it records
and replays like an NMEA ACU), and sends the corrected heading with the protocol's own command
(``write()`` of the runtime's HDT/THS bytes is translated to it).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Mapping
from typing import Any, ClassVar, Literal, Protocol

from pydantic import Field, field_validator, model_validator

from app.configbase import Port, SerialParams
from app.devices.acu_seatel import AcuReply, SeaTelDac
from app.devices.base import Link, Role, Sink, Source
from app.devices.driver import Driver, SourceBase
from app.devices.serial_port import Parity, open_serial, wait_for_node
from app.devices.tcp import open_tcp
from app.nmea.build import psats
from app.nmea.framing import Framer
from app.nmea.parse import parse
from app.nmea.sentences import HDT, THS


class PollProtocol(Protocol):
    """What a poll-based ACU protocol module provides (sans-I/O)."""

    name: ClassVar[str]
    default_baudrate: ClassVar[int]

    def poll_requests(self) -> list[bytes]: ...

    def feed(self, data: bytes) -> list[AcuReply]: ...

    def heading_command(self, heading_deg: float) -> bytes: ...


POLL_PROTOCOLS: dict[str, type[SeaTelDac]] = {SeaTelDac.name: SeaTelDac}
"""Protocol name (the source ``kind`` in the configuration) -> protocol class."""


class PollSource(Source):
    """An ACU polled over a serial port (``device``) or TCP (``host``/``port``)."""

    def __init__(
        self,
        name: str,
        role: Role | None,
        sink: Sink,
        *,
        protocol: PollProtocol,
        device: str | None = None,
        host: str | None = None,
        port: int | None = None,
        baudrate: int | None = None,
        bytesize: int = 8,
        parity: Parity = "N",
        stopbits: float = 1,
        poll_hz: float = 1.0,
        reply_timeout_s: float = 0.5,
        **kw: Any,
    ) -> None:
        super().__init__(name, role, sink, **kw)
        if (device is None) == (host is None or port is None):
            raise ValueError("a poll source needs either device, or host and port")
        if not poll_hz > 0:
            raise ValueError(f"poll_hz {poll_hz!r} must be > 0")
        self.kind = protocol.name
        self._health.kind = protocol.name
        self.protocol = protocol
        self.device = device
        self.host = host
        self.port = port
        self.serial_kw: dict[str, Any] = {
            "baudrate": baudrate or protocol.default_baudrate,
            "bytesize": bytesize,
            "parity": parity,
            "stopbits": stopbits,
        }
        self.poll_hz = poll_hz
        self.reply_timeout_s = reply_timeout_s
        self.replies = 0
        self._reply = asyncio.Event()
        where = device if device is not None else f"{host}:{port}"
        self._health.detail.update({"address": where, "poll_hz": poll_hz, "replies": 0})

    async def _open(self) -> Link:
        if self.device is not None:
            return await open_serial(self.device, **self.serial_kw)
        assert self.host is not None and self.port is not None
        return await open_tcp(self.host, self.port)

    async def _wait_retry(self, delay: float) -> None:
        if self.device is not None:
            await wait_for_node(self.device, delay)
        else:
            await asyncio.sleep(delay)

    async def _session(self, link: Link) -> None:
        pump = asyncio.ensure_future(link.pump(self._on_bytes, self.no_data_timeout_s))
        poll = asyncio.ensure_future(self._poll(link))
        try:
            await asyncio.wait({pump, poll}, return_when=asyncio.FIRST_COMPLETED)
            if not pump.done():
                # a poll that failed to write on a link that just ended (no data, closed by the
                # peer) is the echo of the end, not its cause: let the link say why it ended
                await asyncio.wait({pump}, timeout=0.1)
        finally:
            for t in (pump, poll):
                if not t.done():
                    t.cancel()
            await asyncio.gather(pump, poll, return_exceptions=True)
        # re-raise what ended the session, the link's own reason first
        for t in (pump, poll):
            if t.done() and not t.cancelled() and t.exception() is not None:
                t.result()

    async def _poll(self, link: Link) -> None:
        loop = asyncio.get_running_loop()
        period = 1.0 / self.poll_hz
        next_cycle = loop.time()
        while True:
            for request in self.protocol.poll_requests():
                self._reply.clear()
                await link.write(request)
                self._health.bytes_out += len(request)
                with contextlib.suppress(TimeoutError):
                    async with asyncio.timeout(self.reply_timeout_s):
                        await self._reply.wait()
            next_cycle += period
            delay = next_cycle - loop.time()
            if delay < 0:  # fell behind (slow replies): do not try to catch up
                next_cycle = loop.time()
                delay = 0
            await asyncio.sleep(delay)

    def _on_data(self, data: bytes, key: str) -> None:
        for reply in self.protocol.feed(data):
            self.replies += 1
            self._reply.set()
            if reply.reject is not None:
                h = self._health
                h.rejected[reply.reject] = h.rejected.get(reply.reject, 0) + 1
            elif reply.status is not None:
                try:
                    line = psats(reply.status)
                except ValueError as e:
                    h = self._health
                    h.rejected["seatel.value"] = h.rejected.get("seatel.value", 0) + 1
                    h.error(f"status not representable: {e}")
                    continue
                self._deliver(line, parse(line))
        self._health.detail["replies"] = self.replies

    async def write(self, data: bytes) -> bool:
        """The runtime's NMEA heading sentences, translated: the heading of the last valid
        ``HDT``/``THS`` in ``data`` goes out as the ACU's own heading command (Sea Tel
        ``Baaaa``); nothing else is sent to a poll-based ACU (counted as a dropped write)."""
        heading = nmea_heading(data)
        if heading is None:
            self._health.writes_dropped += 1
            return False
        return await super().write(self.protocol.heading_command(heading))

    async def write_heading(self, heading_deg: float, nmea: bytes) -> bool:
        """Send the heading with the ACU's own command (e.g. Sea Tel ``Baaaa``), not NMEA."""
        return await super().write(self.protocol.heading_command(heading_deg))


def nmea_heading(data: bytes) -> float | None:
    """The true heading of the last valid HDT or THS sentence in ``data``, else None."""
    framer = Framer(max_len=256)
    heading: float | None = None
    for line in framer.feed(data) + framer.flush():
        v = parse(line)
        valid_ths = isinstance(v, THS) and v.heading_deg is not None and v.mode != "V"
        if isinstance(v, HDT | THS) and (isinstance(v, HDT) or valid_ths):
            heading = v.heading_deg
    return heading


def make_poll_protocol(kind: str, **options: Any) -> PollProtocol:
    """Instantiate the protocol registered under ``kind`` with its options."""
    try:
        cls = POLL_PROTOCOLS[kind]
    except KeyError:
        raise ValueError(
            f"no poll protocol {kind!r} (known: {', '.join(POLL_PROTOCOLS)})"
        ) from None
    return cls(**options)


# ------------------------------------------------------------------------------------------------
# the kinds


class SeaTelSourceConfig(SourceBase, SerialParams):
    kind: Literal["seatel"]
    role: Role = "acu"
    device: str | None = None
    host: str | None = None
    port: Port | None = None
    baudrate: int = 9600
    poll_hz: float = Field(1.0, gt=0, le=10)
    reply_timeout_s: float = Field(0.5, gt=0, le=10)
    lock_threshold: float  # signal level at or above which the antenna counts as locked

    @field_validator("role")
    @classmethod
    def _role(cls, v: Role) -> Role:
        if v != "acu":
            raise ValueError("a seatel source is an acu")
        return v

    @model_validator(mode="after")
    def _where(self) -> SeaTelSourceConfig:
        if (self.device is None) == (self.host is None or self.port is None):
            raise ValueError("give either device (serial), or host and port (TCP)")
        return self


def _seatel_from_config(
    cfg: SeaTelSourceConfig, sink: Sink, overrides: Mapping[str, Any]
) -> PollSource:
    return PollSource(
        cfg.name,
        cfg.role,
        sink,
        protocol=make_poll_protocol(cfg.kind, lock_threshold=cfg.lock_threshold),
        device=cfg.device,
        host=cfg.host,
        port=cfg.port,
        baudrate=cfg.baudrate,
        bytesize=cfg.bytesize,
        parity=cfg.parity,
        stopbits=cfg.stopbits,
        poll_hz=cfg.poll_hz,
        reply_timeout_s=cfg.reply_timeout_s,
        **({"no_data_timeout_s": cfg.no_data_timeout_s} | dict(overrides)),
    )


SEATEL_DRIVER = Driver("seatel", SeaTelSourceConfig, _seatel_from_config, writable=True)
