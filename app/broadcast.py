"""Fan-out of live events to stream clients (SSE, WebSocket, the console) without ever blocking
the engine.

`Hub.publish` is synchronous and O(subscribers): it never awaits. Each subscriber has
- one *latest* slot per coalesced event kind (``heading``, ``status``, ``sentence``): a slow reader
  gets the newest value, never a backlog;
- a bounded queue for discrete events (proposals, corrections, alarms, actions): a reader that
  lets it overflow is dropped (its iterator ends), so a dead client costs nothing for long.

Every subscriber gets the very same data object of an event; :func:`encoded` serialises it once
per event and format, however many stream clients send it. A publisher with nothing cheap to
publish asks :meth:`Hub.wants` first (the heading is built per compass sample only while some
client takes headings).

Resume: every discrete event gets an id ``<boot>.<n>`` (``boot`` names this hub's life, ``n``
counts from 1) and the last ``replay_size`` of them (256 by default) are kept. A client that
comes back with the id of the last event it saw (SSE ``Last-Event-ID``) is first sent the kept
events after it (:meth:`Subscription.resume`); with an id of an earlier life (the server
restarted) it is sent every kept event of this life. Coalesced events carry no id: the first
``status`` and ``heading`` after a reconnect are the current ones anyway.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections import deque
from collections.abc import AsyncIterator, Iterable, Mapping
from types import TracebackType
from typing import Any

from app.api.wire import wire  # the API's time and number rule, applied once per event

Event = tuple[str, dict[str, Any]]

DEFAULT_COALESCED = frozenset({"heading", "status", "sentence"})

_COMPACT = (",", ":")
_SPACED = (", ", ": ")


class Published(dict[str, Any]):
    """The data of one published event, as every subscriber gets it: a plain dict (compares and
    serialises as one) that remembers its JSON text once made (see :func:`encoded`)."""

    __slots__ = ("_compact", "_spaced", "event_id")

    def __init__(self, data: Mapping[str, Any], event_id: str | None = None) -> None:
        super().__init__(data)
        self._compact: str | None = None
        self._spaced: str | None = None
        self.event_id = event_id  # discrete events only (see "Resume" above)


def encoded(data: dict[str, Any], *, compact: bool = True) -> str:
    """``json.dumps(wire(data))`` (times and numbers by the API's rule, app/api/wire.py) with
    compact (``,`` ``:``) or default (``, `` ``: ``) separators; for a :class:`Published` event
    made once, whatever the number of clients asking."""
    if type(data) is not Published:
        return json.dumps(wire(data), separators=_COMPACT if compact else _SPACED)
    if compact:
        text = data._compact
        if text is None:
            text = data._compact = json.dumps(wire(data), separators=_COMPACT)
    else:
        text = data._spaced
        if text is None:
            text = data._spaced = json.dumps(wire(data), separators=_SPACED)
    return text


def ws_text(event: str, data: dict[str, Any]) -> str:
    """``json.dumps({"event": event, "data": data})`` (a WebSocket text frame of the stream),
    the data's part made once per event (:func:`encoded`)."""
    return f'{{"event": {json.dumps(event)}, "data": {encoded(data, compact=False)}}}'


class Subscription:
    """An async iterator of ``(event, data)``; use as an async context manager."""

    def __init__(self, hub: Hub, kinds: frozenset[str] | None, max_queue: int) -> None:
        self._hub = hub
        self._kinds = kinds
        self._latest: dict[str, dict[str, Any]] = {}
        self._queue: deque[Event] = deque()
        self._max_queue = max_queue
        self._wake = asyncio.Event()
        self.dropped = False
        self.closed = False

    # called by the hub, synchronously
    def _offer(self, event: str, data: dict[str, Any], coalesce: bool) -> None:
        if self.closed or (self._kinds is not None and event not in self._kinds):
            return
        if coalesce:
            # keep the position fair: a fresh value replaces the old one in the latest slot
            self._latest.pop(event, None)
            self._latest[event] = data
        else:
            if len(self._queue) >= self._max_queue:
                self.dropped = True
                self.close()
                return
            self._queue.append((event, data))
        self._wake.set()

    def resume(self, last_event_id: str | None) -> int:
        """Queue the kept discrete events published after ``last_event_id`` (ahead of anything
        queued since); returns how many. None or an unparseable id: nothing."""
        if not last_event_id:
            return 0
        missed = [
            (event, data)
            for event, data in self._hub.after(last_event_id)
            if self._kinds is None or event in self._kinds
        ]
        seen = {id(d) for _, d in missed}  # published since subscribing: already queued once
        queued = [item for item in self._queue if id(item[1]) not in seen]
        self._queue = deque(missed + queued)
        if missed:
            self._wake.set()
        return len(missed)

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._hub._remove(self)
            self._wake.set()

    async def __aenter__(self) -> Subscription:
        return self

    async def __aexit__(
        self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def __aiter__(self) -> AsyncIterator[Event]:
        return self

    async def __anext__(self) -> Event:
        while True:
            if self._queue:
                return self._queue.popleft()
            if self._latest:
                event = next(iter(self._latest))
                return event, self._latest.pop(event)
            if self.closed:
                raise StopAsyncIteration
            self._wake.clear()
            await self._wake.wait()

    async def next(self, within_s: float | None = None) -> Event | None:
        """The next event, or None after ``within_s`` seconds (for keep-alives) or when the
        subscription has ended (check ``closed``)."""
        try:
            return await asyncio.wait_for(self.__anext__(), within_s)
        except (TimeoutError, StopAsyncIteration):
            return None


REPLAY_SIZE = 256  # discrete events kept for Last-Event-ID resume (docs/api.md)


class Hub:
    def __init__(
        self,
        coalesced: Iterable[str] = DEFAULT_COALESCED,
        max_queue: int = 256,
        replay_size: int = REPLAY_SIZE,
        boot: str | None = None,
    ) -> None:
        self.boot = boot or format(int(time.time() * 1000), "x")
        self._seq = 0
        self._kept: deque[tuple[int, str, Published]] = deque(maxlen=replay_size)
        self._subs: list[Subscription] = []
        self._coalesced = frozenset(coalesced)
        self._max_queue = max_queue
        self.published = 0
        self.dropped_clients = 0
        self.clients = 0  # subscriptions open now

    def subscribe(self, kinds: Iterable[str] | None = None) -> Subscription:
        sub = Subscription(self, frozenset(kinds) if kinds is not None else None, self._max_queue)
        self._subs.append(sub)
        self.clients = len(self._subs)
        return sub

    def wants(self, event: str) -> bool:
        """Whether any subscriber takes ``event`` (False at once when nobody is subscribed)."""
        for sub in self._subs:
            kinds = sub._kinds
            if kinds is None or event in kinds:
                return True
        return False

    def after(self, last_event_id: str) -> list[Event]:
        """The kept discrete events after ``last_event_id`` (every kept one when the id is of
        another life of the hub; none when it cannot be read)."""
        boot, _, n = last_event_id.strip().rpartition(".")
        try:
            seq = int(n)
        except ValueError:
            return []
        if boot != self.boot:
            seq = 0
        return [(event, data) for s, event, data in self._kept if s > seq]

    def publish(self, event: str, data: Mapping[str, Any]) -> None:
        self.published += 1
        coalesce = event in self._coalesced
        if coalesce:
            if not self._subs:
                return
            shared = Published(data)  # one object, serialised at most once per format
        else:
            self._seq += 1
            shared = Published(data, f"{self.boot}.{self._seq}")
            self._kept.append((self._seq, event, shared))
        for sub in tuple(self._subs):
            sub._offer(event, shared, coalesce)

    def _remove(self, sub: Subscription) -> None:
        try:
            self._subs.remove(sub)
        except ValueError:
            return
        self.clients = len(self._subs)
        if sub.dropped:
            self.dropped_clients += 1

    def close_all(self) -> None:
        """End every subscription (on shutdown, so open streams finish and uvicorn can stop)."""
        for sub in tuple(self._subs):
            sub.close()
