"""UDP transport: listen on a port, unicast or a multicast group.

Each datagram holds whole sentences (a missing final CR LF is tolerated). IEC 61162-450 style
datagrams are understood too: a ``UdPbC\\0`` header is removed, and the tag block in front of
each sentence (``\\s:GP0001,n:42*hh\\``) is stripped before framing, so only the sentence is
delivered. Each sender is framed on its own. Writes go to ``reply_to`` if configured, else to
the most recent sender.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import socket
import struct
from collections.abc import Mapping
from typing import Any, Literal

from pydantic import field_validator

from app.configbase import Port
from app.devices.base import LineSource, Link, NoData, OnData, Role, Sink
from app.devices.driver import Driver, SourceBase, line_options

IEC_450_HEADER = b"UdPbC\x00"


def unwrap_datagram(data: bytes) -> bytes:
    """Datagram -> framable bytes: drop an IEC 61162-450 header and tag blocks, make sure the
    last sentence ends with a line end. Pure function."""
    if data.startswith(IEC_450_HEADER):
        data = data[len(IEC_450_HEADER) :]
    if b"\\" in data:
        out = []
        for line in data.replace(b"\r\n", b"\n").split(b"\n"):
            while line.startswith(b"\\"):
                end = line.find(b"\\", 1)
                if end < 0:
                    break
                line = line[end + 1 :]
            out.append(line)
        data = b"\r\n".join(out)
    if not data.endswith((b"\n", b"\r")):
        data += b"\r\n"
    return data


class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, link: _UdpLink) -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        self.link.received(data, addr)

    def error_received(self, exc: Exception) -> None:
        self.link.source._health.error(f"udp: {exc}")

    def connection_lost(self, exc: Exception | None) -> None:
        if not self.link.ended.done():
            self.link.ended.set_exception(exc or ConnectionError("socket closed"))


class _UdpLink(Link):
    def __init__(self, source: UdpSource) -> None:
        self.source = source
        self.transport: asyncio.DatagramTransport | None = None
        loop = asyncio.get_running_loop()
        self.ended: asyncio.Future[None] = loop.create_future()
        self.last_sender: tuple[str, int] | None = None
        self._on_data: OnData | None = None
        self._timer: asyncio.TimerHandle | None = None
        self._timeout = 0.0
        self._last = loop.time()
        self._loop = loop

    def received(self, data: bytes, addr: tuple[Any, int]) -> None:
        self.last_sender = (str(addr[0]), int(addr[1]))
        self._last = self._loop.time()
        if self._on_data is not None:
            self._on_data(unwrap_datagram(data), f"{addr[0]}:{addr[1]}")

    def _check(self) -> None:
        due = self._last + self._timeout
        if self._loop.time() < due:
            self._timer = self._loop.call_at(due, self._check)
        elif not self.ended.done():
            self.ended.set_exception(NoData(f"no data for {self._timeout:g} s"))

    async def pump(self, on_data: OnData, no_data_timeout_s: float) -> None:
        self._on_data = on_data
        self._timeout = no_data_timeout_s
        self._last = self._loop.time()
        if no_data_timeout_s > 0:
            self._timer = self._loop.call_at(self._last + no_data_timeout_s, self._check)
        await asyncio.shield(self.ended)

    async def write(self, data: bytes) -> None:
        target = self.source.reply_to or self.last_sender
        if self.transport is None or target is None:
            raise ConnectionError("nobody to send to (no reply_to, no sender seen yet)")
        self.transport.sendto(data, target)

    async def close(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
        if self.transport is not None:
            self.transport.close()
        if not self.ended.done():
            self.ended.set_result(None)
        with contextlib.suppress(BaseException):
            await self.ended


def _make_socket(host: str, port: int, group: str | None, interface: str) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if hasattr(socket, "SO_REUSEPORT") and group is not None:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        sock.bind((group if group is not None else host, port))
        if group is not None:
            mreq = struct.pack("4s4s", socket.inet_aton(group), socket.inet_aton(interface))
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
        sock.setblocking(False)
    except BaseException:
        sock.close()
        raise
    return sock


class UdpSource(LineSource):
    """NMEA datagrams on a UDP port (unicast or a multicast group)."""

    kind = "udp"

    def __init__(
        self,
        name: str,
        role: Role | None,
        sink: Sink,
        *,
        port: int,
        host: str = "0.0.0.0",
        group: str | None = None,
        interface: str = "0.0.0.0",
        reply_to: tuple[str, int] | None = None,
        **kw: Any,
    ) -> None:
        super().__init__(name, role, sink, **kw)
        self.host = host
        self.port = port
        self.group = group
        self.interface = interface
        self.reply_to = reply_to
        self.bound: tuple[str, int] | None = None
        self._bound_event = asyncio.Event()
        where = f"{group}:{port} on {interface}" if group else f"{host}:{port}"
        self._health.detail.update({"listen": where})

    async def wait_bound(self) -> tuple[str, int]:
        await self._bound_event.wait()
        assert self.bound is not None
        return self.bound

    async def _open(self) -> Link:
        loop = asyncio.get_running_loop()
        link = _UdpLink(self)
        sock = _make_socket(self.host, self.port, self.group, self.interface)
        transport, _ = await loop.create_datagram_endpoint(lambda: _UdpProtocol(link), sock=sock)
        link.transport = transport
        name = sock.getsockname()
        self.bound = (str(name[0]), int(name[1]))
        where = self.group or self.host
        self._health.detail["listen"] = f"{where}:{self.bound[1]}" + (
            f" on {self.interface}" if self.group else ""
        )
        self._bound_event.set()
        return link

    def _session_ended(self) -> None:
        self._bound_event.clear()


# ------------------------------------------------------------------------------------------------
# the kind


def _host_port(v: str) -> tuple[str, int]:
    host, sep, port = v.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) <= 65535:
        raise ValueError(f"{v!r} is not host:port")
    return host, int(port)


class UdpSourceConfig(SourceBase):
    kind: Literal["udp"]
    port: Port
    host: str = "0.0.0.0"  # bind address (unicast)
    group: str | None = None  # IPv4 multicast group to join
    interface: str = "0.0.0.0"  # interface address for the multicast membership
    reply_to: str | None = None  # host:port for writes; default: the last sender

    @field_validator("group")
    @classmethod
    def _group(cls, v: str | None) -> str | None:
        if v is not None:
            try:
                ok = ipaddress.IPv4Address(v).is_multicast
            except ValueError:
                ok = False
            if not ok:
                raise ValueError(f"{v!r} is not an IPv4 multicast address (224.0.0.0/4)")
        return v

    @field_validator("interface")
    @classmethod
    def _interface(cls, v: str) -> str:
        try:
            ipaddress.IPv4Address(v)
        except ValueError:
            raise ValueError(f"{v!r} is not an IPv4 interface address") from None
        return v

    @field_validator("reply_to")
    @classmethod
    def _reply_to(cls, v: str | None) -> str | None:
        if v is not None:
            _host_port(v)
        return v

    @property
    def reply_address(self) -> tuple[str, int] | None:
        return None if self.reply_to is None else _host_port(self.reply_to)


def _from_config(cfg: UdpSourceConfig, sink: Sink, overrides: Mapping[str, Any]) -> UdpSource:
    return UdpSource(
        cfg.name,
        cfg.role,
        sink,
        port=cfg.port,
        host=cfg.host,
        group=cfg.group,
        interface=cfg.interface,
        reply_to=cfg.reply_address,
        **(line_options(cfg) | dict(overrides)),
    )


DRIVER = Driver("udp", UdpSourceConfig, _from_config, writable=True)
