"""A device in memory: a :class:`~app.devices.base.Link` whose far end is the test, not a wire.

Theory of operation
-------------------
Every source opens its transport through one method, :meth:`Source._open`, which returns a
:class:`~app.devices.base.Link`; reconnect, the no-data timeout, health, framing, parsing and
delivery are all done above that seam (``app/devices/base.py``). So the contract of a source can
be tested without a port, a pty or a socket by handing it a link whose other end is code, in the
way httpx's ``MockTransport`` stands in for the network with a function from request to
response:

* :class:`MemoryLink` is a :class:`~app.devices.base.ProtocolLink` (the very class the serial and
  TCP transports use) on a transport that lives in memory. :meth:`MemoryLink.feed` is the device
  sending bytes (optionally on a stream key, as a TCP server's peers are), :meth:`MemoryLink.hang_up`
  is the device closing the connection (or failing it with an ``OSError``). What the source
  writes is kept in :attr:`MemoryLink.written`; a ``reply`` function, when given, answers each
  write as the device would (``FakeDac().respond`` answers Sea Tel polls), delivered on the next
  turn of the loop like bytes from a real peer.
* :class:`MemoryTransport` is what ``_open`` returns links from: a queue of prepared links, or
  exceptions to raise (a refused open), then, when given, a ``factory`` for a device that takes
  every new connection. When there is neither, opening waits until a link is added, as a device
  that is not there yet.
* :class:`MemorySource` is a :class:`~app.devices.base.LineSource` (NMEA lines: framing and
  parsing) over a :class:`MemoryTransport`. A source of your own with its own ``_on_data`` or
  ``_session`` (a poll-based ACU, say) is tested the same way by overriding ``_open`` with
  ``return await transport.open()``.

The timing is the real one (the no-data timeout and backoff are real seconds of the running
loop), and a link must be made inside a running loop, like any ``ProtocolLink``. What a memory
link cannot test is the transport itself (a pty's reads, a socket's errors, hotplug): those tests
stay on real ptys and sockets.
"""

from __future__ import annotations

import asyncio
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

from app.devices.base import LineSource, Link, OnData, ProtocolLink, Role, Sink

Reply = Callable[[bytes], bytes | None]
"""The device's answer to bytes written to it (``b""`` or ``None``: no answer)."""


class _MemoryPipe(asyncio.Transport):
    """The transport under a :class:`MemoryLink`: writes are kept, reads come from ``feed``."""

    def __init__(self, link: MemoryLink) -> None:
        super().__init__()
        self._link = link
        self._closing = False

    def write(self, data: bytes | bytearray | memoryview) -> None:
        self._link._written(bytes(data))

    def get_write_buffer_size(self) -> int:
        return 0

    def is_closing(self) -> bool:
        return self._closing

    def close(self) -> None:
        self.abort()

    def abort(self) -> None:
        if not self._closing:
            self._closing = True
            asyncio.get_running_loop().call_soon(self._link.connection_lost, None)


class MemoryLink(ProtocolLink):
    """One connection to a device that is the caller: ``feed`` bytes in, read ``written``."""

    def __init__(self, *, key: str = "memory", reply: Reply | None = None) -> None:
        super().__init__(key=key)
        self.reply = reply
        self.written: list[bytes] = []
        self.pipe = _MemoryPipe(self)

    def opened(self) -> None:
        """The source opened this link (its no-data timeout counts from now)."""
        if self.transport is None:
            self.connection_made(self.pipe)

    async def pump(self, on_data: OnData, no_data_timeout_s: float) -> None:
        self.opened()  # a link handed out by a source's own ``_open``, not a MemoryTransport
        await super().pump(on_data, no_data_timeout_s)

    @property
    def closed(self) -> bool:
        """The source (or the device) has closed this link."""
        return self.pipe.is_closing()

    def feed(self, data: bytes, key: str | None = None) -> None:
        """The device sends ``data`` (on stream ``key``: the link's own key by default)."""
        if self.closed:
            raise ConnectionError("memory link closed")
        if key is None or key == self.key:
            self.data_received(data)
        else:
            self._last = self._loop.time()
            if self._on_data is None:
                raise RuntimeError("a second stream key needs a pumping link")
            self._on_data(data, key)

    def hang_up(self, error: OSError | None = None) -> None:
        """The device ends the connection: closed by the peer, or failed with ``error``."""
        if not self.closed:
            self.pipe._closing = True
            self.connection_lost(error)

    def _written(self, data: bytes) -> None:
        self.written.append(data)
        if self.reply is not None:
            answer = self.reply(data)
            if answer:
                self._loop.call_soon(self._answer, answer)

    def _answer(self, data: bytes) -> None:
        if not self.closed:
            self.data_received(data)


class MemoryTransport:
    """The links (or open failures) a memory source's ``_open`` hands out, in order."""

    def __init__(
        self,
        items: Iterable[Link | BaseException] = (),
        *,
        factory: Callable[[], Link] | None = None,
    ) -> None:
        self._queue: deque[Link | BaseException] = deque(items)
        self.factory = factory
        self._added: asyncio.Event | None = None
        self.opened: list[Link] = []
        self.attempts = 0

    def add(self, item: Link | BaseException) -> None:
        """Make the next open return this link (or raise this exception)."""
        self._queue.append(item)
        if self._added is not None:
            self._added.set()

    async def open(self) -> Link:
        """What ``Source._open`` returns: the next link, raising a queued exception, or waiting
        (within the source's ``open_timeout_s``) until one is added."""
        self.attempts += 1
        if not self._queue and self.factory is not None:
            self._queue.append(self.factory())
        while not self._queue:
            if self._added is None:
                self._added = asyncio.Event()
            self._added.clear()
            await self._added.wait()
        item = self._queue.popleft()
        if isinstance(item, BaseException):
            raise item
        if isinstance(item, MemoryLink):
            item.opened()
        self.opened.append(item)
        return item


class MemorySource(LineSource):
    """An NMEA line source whose device is in memory (see the module docstring)."""

    kind = "memory"

    def __init__(
        self,
        name: str,
        role: Role | None,
        sink: Sink,
        *,
        transport: MemoryTransport | None = None,
        **kw: Any,
    ) -> None:
        super().__init__(name, role, sink, **kw)
        self.transport = transport if transport is not None else MemoryTransport()
        self._health.detail.update({"address": "memory"})

    async def _open(self) -> Link:
        return await self.transport.open()

    @property
    def link(self) -> MemoryLink:
        """The link of the current session (the last one opened)."""
        link = self.transport.opened[-1]
        if not isinstance(link, MemoryLink):  # pragma: no cover - a caller's own Link
            raise TypeError("the current link is not a MemoryLink")
        return link
