"""Byte transports for output consumers. `send` is synchronous and never blocks: each transport
buffers a bounded amount and drops (counted) past it, so a stuck consumer cannot stall the
engine."""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import random
import socket
from collections.abc import Callable
from typing import Any

# Past this many unsent bytes a TCP client is disconnected / a serial write is dropped:
# at 4800 baud this is several seconds of HDT+THS, far more than a healthy link ever queues.
MAX_BUFFER_BYTES = 16_384
KERNEL_SNDBUF_BYTES = 16_384


class Transport:
    last_error: str | None = None
    dropped: int = 0

    async def start(self) -> None:
        return None

    async def stop(self) -> None:
        return None

    def send(self, data: bytes) -> None:
        raise NotImplementedError

    def describe(self) -> str:
        raise NotImplementedError

    def health(self) -> dict[str, Any]:
        return {"dropped": self.dropped}


class UdpTransport(Transport):
    """Datagrams to a unicast or multicast address (one datagram per send)."""

    def __init__(self, host: str, port: int, *, ttl: int = 1, interface: str | None = None) -> None:
        self.host, self.port = host, port
        self._sock: socket.socket | None = None
        self._ttl = ttl
        self._interface = interface
        self.multicast = ipaddress.ip_address(host).is_multicast
        self.sent = 0

    async def start(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setblocking(False)
        if self.multicast:
            s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, self._ttl)
            s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            if self._interface:
                s.setsockopt(
                    socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(self._interface)
                )
        self._sock = s

    async def stop(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def send(self, data: bytes) -> None:
        if self._sock is None:
            self.dropped += 1
            return
        try:
            self._sock.sendto(data, (self.host, self.port))
            self.sent += 1
        except (BlockingIOError, InterruptedError):
            self.dropped += 1
        except OSError as e:  # e.g. no route: counted, the next send tries again
            self.dropped += 1
            self.last_error = f"{type(e).__name__}: {e}"

    def describe(self) -> str:
        return f"udp {'multicast ' if self.multicast else ''}{self.host}:{self.port}"

    def health(self) -> dict[str, Any]:
        return {"dropped": self.dropped, "datagrams": self.sent, "state": "up"}


class TcpServerTransport(Transport):
    """Listens; every connected client gets every sentence. A client that stops reading is
    disconnected once its buffer passes MAX_BUFFER_BYTES."""

    def __init__(self, host: str, port: int) -> None:
        self.host, self.port = host, port
        self._server: asyncio.Server | None = None
        self._clients: set[asyncio.StreamWriter] = set()
        self.disconnected_slow = 0
        self.accepted = 0

    async def start(self) -> None:
        self._server = await asyncio.start_server(self._on_client, self.host, self.port)
        sock = self._server.sockets[0]
        self.port = sock.getsockname()[1]

    async def _on_client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        sock = writer.get_extra_info("socket")
        if sock is not None:
            # a small kernel buffer: a consumer wants fresh headings, not seconds of old ones
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, KERNEL_SNDBUF_BYTES)
        self._clients.add(writer)
        self.accepted += 1
        try:
            # consumers do not talk to us; read only to notice the close
            while await reader.read(1024):
                pass
        except (ConnectionError, OSError):
            pass
        finally:
            self._clients.discard(writer)
            writer.close()

    def send(self, data: bytes) -> None:
        for w in tuple(self._clients):
            if w.is_closing():
                self._clients.discard(w)
                continue
            if w.transport.get_write_buffer_size() > MAX_BUFFER_BYTES:
                self.disconnected_slow += 1
                self._clients.discard(w)
                w.transport.abort()
                continue
            w.write(data)

    async def stop(self) -> None:
        for w in tuple(self._clients):
            w.transport.abort()
        self._clients.clear()
        if self._server is not None:
            self._server.close()
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._server.wait_closed(), 2.0)
            self._server = None

    def describe(self) -> str:
        return f"tcp-server {self.host}:{self.port}"

    def health(self) -> dict[str, Any]:
        return {
            "dropped": self.dropped,
            "clients": len(self._clients),
            "accepted": self.accepted,
            "disconnected_slow": self.disconnected_slow,
            "state": "up" if self._server is not None else "down",
        }


class SerialTransport(Transport):
    """A serial port written to; reopened with backoff when it fails (unplugged adapter)."""

    def __init__(self, device: str, baudrate: int = 4800, **serial_kwargs: Any) -> None:
        self.device = device
        self.baudrate = baudrate
        self._kwargs = serial_kwargs
        self._writer: asyncio.StreamWriter | None = None
        self._task: asyncio.Task[None] | None = None
        self.state = "down"
        self._lost = asyncio.Event()

    async def start(self) -> None:
        self._task = asyncio.create_task(self._run(), name=f"serial-out {self.device}")

    async def _run(self) -> None:
        import serial_asyncio_fast

        delay = 0.25
        while True:
            try:
                self.state = "connecting"
                reader, writer = await serial_asyncio_fast.open_serial_connection(
                    url=self.device, baudrate=self.baudrate, **self._kwargs
                )
            except (OSError, ValueError) as e:
                self.state = "down"
                self.last_error = f"{type(e).__name__}: {e}"
                await asyncio.sleep(delay * random.uniform(0.8, 1.2))
                delay = min(delay * 2, 30.0)
                continue
            self._writer, self.state, delay = writer, "up", 0.25
            self._lost.clear()
            try:
                # nothing to read from a consumer; a read error or EOF means the port is gone
                while await reader.read(256):
                    pass
            except (OSError, asyncio.IncompleteReadError) as e:
                self.last_error = f"{type(e).__name__}: {e}"
            finally:
                self._writer = None
                self.state = "down"
                writer.close()
            await asyncio.sleep(delay)

    def send(self, data: bytes) -> None:
        w = self._writer
        if w is None or w.is_closing() or w.transport.get_write_buffer_size() > MAX_BUFFER_BYTES:
            self.dropped += 1
            return
        try:
            w.write(data)
        except OSError as e:
            self.dropped += 1
            self.last_error = f"{type(e).__name__}: {e}"

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._task
            self._task = None
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def describe(self) -> str:
        return f"serial {self.device} @{self.baudrate}"

    def health(self) -> dict[str, Any]:
        return {"dropped": self.dropped, "state": self.state}


class CallbackTransport(Transport):
    """Hands the bytes to a function (e.g. a device source writing to the ACU over its link)."""

    def __init__(self, description: str, fn: Callable[[bytes], None]) -> None:
        self._description = description
        self._fn = fn

    def send(self, data: bytes) -> None:
        self._fn(data)

    def describe(self) -> str:
        return self._description
