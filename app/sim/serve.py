"""Serving a simulator over real transports, in real time.

:class:`SimulatorServer` paces a :class:`~app.sim.simulator.Simulator` against the event loop's
clock and writes each device's lines (CR LF terminated) to

- a pseudo-terminal per role (:meth:`SimulatorServer.open_ptys`; a reader opens the slave path
  like any serial port), and/or
- a TCP server per role on 127.0.0.1 (:meth:`SimulatorServer.serve_tcp`; every connected
  client gets every line from when it connected).

Writes never block the loop: a pty nobody has open is skipped (no stale backlog for the next
reader), a pty or client that stops reading loses lines (counted) and a TCP client more than
64 KiB behind is dropped. Lines a consumer writes to the ACU's pty or connection are read: an
HDT or THS heading there becomes the heading fed to the ACU (as a real ACU takes its ship
heading), lapsing back to the raw compass 5 s after the last one.

Usage::

    server = SimulatorServer(Simulator("demo", seed=0))
    paths = server.open_ptys()                    # {"compass": "/dev/pts/7", ...}
    addrs = await server.serve_tcp("127.0.0.1")   # {"compass": ("127.0.0.1", 40123), ...}
    await server.start()                          # pacing task in the background
    ...
    await server.stop()                           # closes ptys, servers, clients
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import select
import socket
import tty
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field

from app.nmea.framing import Framer
from app.nmea.parse import parse
from app.nmea.sentences import HDT, THS
from app.sim.simulator import ROLES, Line, Simulator, TruthSample

log = logging.getLogger("satcompass.sim")

_TCP_BACKLOG_LIMIT = 64 * 1024  # bytes queued for a client beyond the kernel's buffer
_TCP_SNDBUF = 16 * 1024
_FED_HEADING_HOLD_S = 5.0


@dataclass(slots=True)
class _Pty:
    role: str
    master: int
    path: str
    framer: Framer = field(default_factory=Framer)
    poller: select.poll = field(default_factory=select.poll)


@dataclass(slots=True)
class Counters:
    lines: dict[str, int] = field(default_factory=lambda: dict.fromkeys(ROLES, 0))
    dropped: dict[str, int] = field(default_factory=lambda: dict.fromkeys(ROLES, 0))
    connections: dict[str, int] = field(default_factory=lambda: dict.fromkeys(ROLES, 0))
    fed_headings: int = 0


class SimulatorServer:
    """Real-time pacing of one simulator, fanned out to ptys and TCP clients."""

    def __init__(
        self,
        simulator: Simulator,
        *,
        speed: float = 1.0,
        tick_s: float = 0.02,
        on_lines: Callable[[list[Line]], object] | None = None,
        on_truth: Callable[[list[TruthSample]], object] | None = None,
    ) -> None:
        if not speed > 0:
            raise ValueError(f"speed {speed!r}: must be positive")
        self.sim = simulator
        self.speed = speed
        self.tick_s = tick_s
        self.on_lines = on_lines
        self.on_truth = on_truth
        self.counters = Counters()
        self._ptys: dict[str, _Pty] = {}
        self._servers: dict[str, asyncio.Server] = {}
        self._clients: dict[str, set[asyncio.StreamWriter]] = {r: set() for r in ROLES}
        self._tasks: set[asyncio.Task[None]] = set()
        self._pacer: asyncio.Task[None] | None = None

    # -- transports ----------------------------------------------------------------------

    def open_ptys(self, roles: Iterable[str] = ROLES) -> dict[str, str]:
        """One pseudo-terminal per role (raw mode); returns the slave tty path per role."""
        out: dict[str, str] = {}
        for role in roles:
            if role not in ROLES:
                raise ValueError(f"role {role!r}: must be one of {', '.join(ROLES)}")
            if role in self._ptys:
                out[role] = self._ptys[role].path
                continue
            master, slave = os.openpty()
            try:
                tty.setraw(slave)  # no echo, no CR/LF translation: bytes as a serial line
                path = os.ttyname(slave)
            finally:
                os.close(slave)  # not held open: a pty nobody reads is detected and skipped
            os.set_blocking(master, False)
            p = _Pty(role, master, path)
            p.poller.register(master, select.POLLOUT)
            self._ptys[role] = p
            out[role] = path
        return out

    async def serve_tcp(
        self, host: str = "127.0.0.1", ports: int | Mapping[str, int] = 0
    ) -> dict[str, tuple[str, int]]:
        """A TCP server per role. ``ports``: 0 (ephemeral ports), a base port (compass, gps,
        acu on base, base+1, base+2) or a mapping role -> port (0 = ephemeral). Returns the
        bound (host, port) per role."""
        if isinstance(ports, int):
            wanted = {r: (0 if ports == 0 else ports + i) for i, r in enumerate(ROLES)}
        else:
            unknown = set(ports) - set(ROLES)
            if unknown:
                raise ValueError(f"unknown role(s) {', '.join(sorted(unknown))}")
            wanted = dict(ports)
        out: dict[str, tuple[str, int]] = {}
        for role, port in wanted.items():
            if role not in self._servers:

                async def handle(
                    reader: asyncio.StreamReader, writer: asyncio.StreamWriter, role: str = role
                ) -> None:
                    await self._client(role, reader, writer)

                self._servers[role] = await asyncio.start_server(handle, host, port)
            sock = self._servers[role].sockets[0].getsockname()
            out[role] = (str(sock[0]), int(sock[1]))
        return out

    async def _client(
        self, role: str, reader: asyncio.StreamReader, writer: asyncio.StreamWriter
    ) -> None:
        task = asyncio.current_task()
        if task is not None:
            self._tasks.add(task)
        sock = writer.get_extra_info("socket")
        if sock is not None:  # a small kernel buffer: a client that stops reading shows soon
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, _TCP_SNDBUF)
        self._clients[role].add(writer)
        self.counters.connections[role] += 1
        framer = Framer()
        try:
            while data := await reader.read(4096):
                if role == "acu":
                    self._fed(framer, data)
        except (ConnectionError, OSError):
            pass
        except asyncio.CancelledError:
            pass  # stopping: end quietly (asyncio logs a connection handler that raises)
        finally:
            self._clients[role].discard(writer)
            writer.close()
            with contextlib.suppress(Exception, asyncio.CancelledError):
                await asyncio.wait_for(writer.wait_closed(), 1.0)
            # a client that does not read would hold close() (flushing to it) for ever, and
            # this task with it: asyncio.run's last cancellation waited on that
            writer.transport.abort()
            if task is not None:
                self._tasks.discard(task)

    def _fed(self, framer: Framer, data: bytes) -> None:
        """Headings a consumer sends the ACU become the heading the ACU uses."""
        for line in framer.feed(data):
            value = parse(line)
            heading = None
            if isinstance(value, HDT) or (isinstance(value, THS) and value.mode != "V"):
                heading = value.heading_deg
            if heading is not None:
                self.sim.set_acu_heading(heading, hold_s=_FED_HEADING_HOLD_S)
                self.counters.fed_headings += 1

    # -- pacing --------------------------------------------------------------------------

    async def start(self) -> None:
        """Start the real-time pacing task (idempotent)."""
        if self._pacer is None or self._pacer.done():
            self._pacer = asyncio.create_task(self._pace(), name="satcompass-sim")

    async def run(self) -> None:
        """Start and keep going until cancelled (then stop)."""
        await self.start()
        try:
            assert self._pacer is not None
            await self._pacer
        finally:
            await self.stop()

    async def _pace(self) -> None:
        loop = asyncio.get_running_loop()
        origin = loop.time() - self.sim.now / self.speed
        while True:
            target = (loop.time() - origin) * self.speed
            lines = self.sim.step_until(target)
            if lines:
                self._dispatch(lines)
                if self.on_lines is not None:
                    self.on_lines(lines)
            truth = self.sim.take_truth()
            if truth and self.on_truth is not None:
                self.on_truth(truth)
            self._read_ptys()
            await asyncio.sleep(self.tick_s)

    def _dispatch(self, lines: list[Line]) -> None:
        per_role: dict[str, list[bytes]] = {}
        for _, role, line in lines:
            per_role.setdefault(role, []).append(line.encode("ascii") + b"\r\n")
            self.counters.lines[role] += 1
        for role, chunks in per_role.items():
            data = b"".join(chunks)
            p = self._ptys.get(role)
            if p is not None:
                self._write_pty(p, data, len(chunks))
            for w in list(self._clients[role]):
                if w.is_closing():
                    continue
                if w.transport.get_write_buffer_size() > _TCP_BACKLOG_LIMIT:
                    log.warning("simulator: %s client not reading, dropped", role)
                    self.counters.dropped[role] += len(chunks)
                    w.transport.abort()  # discard its backlog: closing would wait to flush it
                    self._clients[role].discard(w)
                    continue
                w.write(data)

    def _write_pty(self, p: _Pty, data: bytes, n: int) -> None:
        events = p.poller.poll(0)
        if events and events[0][1] & select.POLLHUP:
            return  # nobody has the slave open: nothing to deliver, no backlog to build
        try:
            written = os.write(p.master, data)
        except BlockingIOError:
            written = 0
        except OSError:
            return
        if written < len(data):
            self.counters.dropped[p.role] += n  # approximate: the reader fell behind

    def _read_ptys(self) -> None:
        p = self._ptys.get("acu")
        if p is None:
            return
        try:
            data = os.read(p.master, 4096)
        except (BlockingIOError, OSError):
            return
        if data:
            self._fed(p.framer, data)

    # -- stopping ------------------------------------------------------------------------

    async def stop(self) -> None:
        """Stop pacing, close the servers, the clients and the ptys."""
        if self._pacer is not None:
            self._pacer.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._pacer
            self._pacer = None
        for server in self._servers.values():
            server.close()
        for clients in self._clients.values():
            for w in clients:
                w.transport.abort()
        if self._tasks:  # closed writers end their readers; give them a moment
            _, pending = await asyncio.wait(set(self._tasks), timeout=1.0)
            for t in pending:
                t.cancel()
        for server in self._servers.values():
            with contextlib.suppress(Exception):
                await server.wait_closed()
        self._servers.clear()
        for p in self._ptys.values():
            with contextlib.suppress(OSError):
                os.close(p.master)
        self._ptys.clear()

    async def __aenter__(self) -> SimulatorServer:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()
