"""TCP transports: a client that connects to a device server / multiplexer, and a server that
devices connect into (several peers at once, each framed on its own)."""

from __future__ import annotations

import asyncio
import contextlib
import socket
from typing import Any

from app.devices.base import LineSource, Link, LinkClosed, NoData, OnData, Role, Sink, StreamLink


async def open_tcp(host: str, port: int) -> StreamLink:
    reader, writer = await asyncio.open_connection(host, port)
    sock = writer.get_extra_info("socket")
    if sock is not None:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
    return StreamLink(reader, writer, key=f"{host}:{port}")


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
    """A listening socket and its connected peers."""

    def __init__(self, source: TcpServerSource) -> None:
        self.source = source
        self.server: asyncio.Server | None = None
        self.peers: dict[str, asyncio.StreamWriter] = {}
        self._on_data: OnData | None = None
        self._pumping = asyncio.Event()
        self._timeout = 0.0
        self._failed: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self._peer_tasks: set[asyncio.Task[None]] = set()

    async def start(self, host: str, port: int) -> None:
        self.server = await asyncio.start_server(self._peer, host, port, reuse_address=True)

    @property
    def address(self) -> tuple[str, int]:
        assert self.server is not None
        addr = self.server.sockets[0].getsockname()
        return str(addr[0]), int(addr[1])

    async def pump(self, on_data: OnData, no_data_timeout_s: float) -> None:
        self._on_data = on_data
        self._timeout = no_data_timeout_s
        self._pumping.set()
        await self._failed  # the server itself only ends when closed

    async def _peer(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        if task is not None:
            self._peer_tasks.add(task)
        src = self.source
        peer = writer.get_extra_info("peername")
        key = f"{peer[0]}:{peer[1]}" if isinstance(peer, tuple) else str(peer)
        if len(self.peers) >= src.max_peers:
            src._health.error(f"peer {key} refused: already {len(self.peers)} peers")
            writer.close()
            return
        self.peers[key] = writer
        src._peers_changed(self)
        link = StreamLink(reader, writer, key=key)
        try:
            await self._pumping.wait()  # an accept can race the pump by one tick
            assert self._on_data is not None
            await link.pump(self._on_data, self._timeout)
        except (LinkClosed, NoData, OSError) as e:
            src._health.error(f"peer {key}: {e}")
        finally:
            self.peers.pop(key, None)
            src._forget_stream(key)
            src._peers_changed(self)
            await link.close()
            if task is not None:
                self._peer_tasks.discard(task)

    async def write(self, data: bytes) -> None:
        if not self.peers:
            raise ConnectionError("no peer connected")
        sent = 0
        for key, w in list(self.peers.items()):
            try:
                w.write(data)
                async with asyncio.timeout(2.0):
                    await w.drain()
                sent += 1
            except (OSError, TimeoutError) as e:
                self.source._health.error(f"peer {key}: write: {e}")
        if not sent:
            raise ConnectionError("no peer accepted the write")

    async def close(self) -> None:
        if self.server is not None:
            self.server.close()
        for w in list(self.peers.values()):
            with contextlib.suppress(Exception):
                w.transport.abort()
        for t in list(self._peer_tasks):
            t.cancel()
        for t in list(self._peer_tasks):
            with contextlib.suppress(BaseException):
                await t
        if not self._failed.done():
            self._failed.set_result(None)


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
