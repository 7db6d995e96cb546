"""TCP transports: a client that connects to a device server / multiplexer, and a server that
devices connect into (several peers at once, each framed on its own)."""

from __future__ import annotations

import asyncio
import contextlib
import socket
from collections.abc import Mapping
from typing import Any, Literal

from pydantic import Field

from app.configbase import Port
from app.devices.base import LineSource, Link, OnData, ProtocolLink, Role, Sink
from app.devices.driver import Driver, SourceBase, line_options


def _tune(transport: asyncio.BaseTransport) -> None:
    sock = transport.get_extra_info("socket")
    if sock is not None:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)


async def open_tcp(host: str, port: int) -> ProtocolLink:
    link = ProtocolLink(key=f"{host}:{port}")
    transport, _ = await asyncio.get_running_loop().create_connection(lambda: link, host, port)
    link.transport = transport
    _tune(transport)
    return link


class TcpClientSource(LineSource):
    """NMEA lines from a TCP server (a serial-to-Ethernet converter, a multiplexer, kplex)."""

    kind = "tcp"

    def __init__(
        self, name: str, role: Role | None, sink: Sink, *, host: str, port: int, **kw: Any
    ) -> None:
        super().__init__(name, role, sink, **kw)
        self.host = host
        self.port = port
        self._health.detail.update({"address": f"{host}:{port}"})

    async def _open(self) -> Link:
        return await open_tcp(self.host, self.port)


class _ServerLink(Link):
    """A listening socket and its connected peers (each peer a :class:`ProtocolLink`)."""

    def __init__(self, source: TcpServerSource) -> None:
        self.source = source
        self.server: asyncio.Server | None = None
        self.peers: dict[str, ProtocolLink] = {}
        self._on_data: OnData | None = None
        self._timeout = 0.0
        self._closed: asyncio.Future[None] = asyncio.get_running_loop().create_future()

    async def start(self, host: str, port: int) -> None:
        loop = asyncio.get_running_loop()
        self.server = await loop.create_server(self._new_peer, host, port, reuse_address=True)

    @property
    def address(self) -> tuple[str, int]:
        assert self.server is not None
        addr = self.server.sockets[0].getsockname()
        return str(addr[0]), int(addr[1])

    def _new_peer(self) -> asyncio.Protocol:
        return _Peer(self)

    def peer_connected(self, peer: ProtocolLink, transport: asyncio.BaseTransport) -> None:
        src = self.source
        name = transport.get_extra_info("peername")
        peer.key = f"{name[0]}:{name[1]}" if isinstance(name, tuple) else str(name)
        if len(self.peers) >= src.max_peers or self._on_data is None:
            why = f"already {len(self.peers)} peers" if self._on_data else "not ready"
            src._health.error(f"peer {peer.key} refused: {why}")
            peer.on_end = None
            transport.close()
            return
        _tune(transport)
        self.peers[peer.key] = peer
        src._peers_changed(self)
        peer.attach(self._on_data, self._timeout)

    def peer_ended(self, peer: ProtocolLink, exc: Exception) -> None:
        if self.peers.get(peer.key) is not peer:
            return
        del self.peers[peer.key]
        src = self.source
        src._health.error(f"peer {peer.key}: {exc}")
        src._forget_stream(peer.key)
        src._peers_changed(self)
        if peer.transport is not None and not peer.transport.is_closing():
            peer.transport.abort()  # type: ignore[attr-defined]

    async def pump(self, on_data: OnData, no_data_timeout_s: float) -> None:
        self._on_data = on_data
        self._timeout = no_data_timeout_s
        await asyncio.shield(self._closed)  # the listener itself only ends when closed

    async def write(self, data: bytes) -> None:
        if not self.peers:
            raise ConnectionError("no peer connected")
        sent = 0
        for key, peer in list(self.peers.items()):
            try:
                await peer.write(data)
                sent += 1
            except ConnectionError as e:
                self.source._health.error(f"peer {key}: write: {e}")
        if not sent:
            raise ConnectionError("no peer accepted the write")

    async def close(self) -> None:
        if self.server is not None:
            self.server.close()
        peers = list(self.peers.values())
        self.peers.clear()
        await asyncio.gather(*(p.close() for p in peers), return_exceptions=True)
        if not self._closed.done():
            self._closed.set_result(None)


class _Peer(ProtocolLink):
    def __init__(self, server: _ServerLink) -> None:
        super().__init__(on_end=server.peer_ended)
        self.server = server

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        super().connection_made(transport)
        self.server.peer_connected(self, transport)


class TcpServerSource(LineSource):
    """NMEA lines from devices that connect to us (several peers; each framed separately).

    State is ``up`` while at least one peer is connected, ``connecting`` while listening with
    none. A silent peer is dropped after the no-data timeout; the listener stays."""

    kind = "tcp-server"

    def __init__(
        self,
        name: str,
        role: Role | None,
        sink: Sink,
        *,
        host: str = "0.0.0.0",
        port: int,
        max_peers: int = 8,
        **kw: Any,
    ) -> None:
        super().__init__(name, role, sink, **kw)
        self.host = host
        self.port = port
        self.max_peers = max_peers
        self.bound: tuple[str, int] | None = None
        self._health.detail.update({"listen": f"{host}:{port}", "peers": []})
        self._listening = asyncio.Event()

    async def wait_listening(self) -> tuple[str, int]:
        """The bound address once listening (handy with port 0)."""
        await self._listening.wait()
        assert self.bound is not None
        return self.bound

    async def _open(self) -> Link:
        link = _ServerLink(self)
        await link.start(self.host, self.port)
        self.bound = link.address
        self._health.detail["listen"] = f"{self.bound[0]}:{self.bound[1]}"
        self._listening.set()
        return link

    async def _session(self, link: Link) -> None:
        self._got_data = True  # a bound listener is a success: keep the backoff small
        self._health.set_state("connecting")
        await super()._session(link)

    def _peers_changed(self, link: _ServerLink) -> None:
        self._health.detail["peers"] = sorted(link.peers)
        if self._link is link:
            self._health.set_state("up" if link.peers else "connecting")

    def _session_ended(self) -> None:
        self._listening.clear()
        self._health.detail["peers"] = []


# ------------------------------------------------------------------------------------------------
# the kinds


class TcpSourceConfig(SourceBase):
    kind: Literal["tcp"]
    host: str = Field(min_length=1)
    port: Port


class TcpServerSourceConfig(SourceBase):
    kind: Literal["tcp-server"]
    host: str = "0.0.0.0"
    port: Port
    max_peers: int = Field(8, ge=1, le=64)


def _client_from_config(
    cfg: TcpSourceConfig, sink: Sink, overrides: Mapping[str, Any]
) -> TcpClientSource:
    return TcpClientSource(
        cfg.name,
        cfg.role,
        sink,
        host=cfg.host,
        port=cfg.port,
        **(line_options(cfg) | dict(overrides)),
    )


def _server_from_config(
    cfg: TcpServerSourceConfig, sink: Sink, overrides: Mapping[str, Any]
) -> TcpServerSource:
    return TcpServerSource(
        cfg.name,
        cfg.role,
        sink,
        host=cfg.host,
        port=cfg.port,
        max_peers=cfg.max_peers,
        **(line_options(cfg) | dict(overrides)),
    )


CLIENT_DRIVER = Driver("tcp", TcpSourceConfig, _client_from_config, writable=True)
SERVER_DRIVER = Driver("tcp-server", TcpServerSourceConfig, _server_from_config, writable=True)
