"""The machinery every device source shares: reconnect, no-data recycling, health, delivery.

Theory of operation
-------------------
A :class:`Source` is one configured device (a compass, a GPS, an ACU) behind one transport.
Like a gpsd driver, a transport only knows how to *open* a connection (:meth:`Source._open`,
returning a :class:`Link`), how a link *pumps* bytes in, and how it *writes*; everything else is
done once, here:

* **Reconnect.** :meth:`Source.run` loops: open, pump until the link ends, close, wait, open
  again. A failed open waits by exponential backoff with jitter (:class:`Backoff`: 0.25 s
  doubling to a 30 s cap); a session that delivered data resets the backoff, so a device that
  was working and is replugged is retried after about 0.25 s, 0.75 s, 1.75 s, ...
* **No-data timeout.** A link that stays open but delivers nothing for ``no_data_timeout_s``
  is closed and reopened at once (a USB-serial adapter reset leaves a handle that never
  delivers again; a TCP peer can hang without closing). ``0`` turns the timeout off.
* **No CPU while down.** Waiting is ``asyncio.sleep`` or a socket/fd readiness wait; nothing
  polls in a tight loop. (The serial transport additionally checks every 0.25 s whether a
  missing device node has reappeared, so a replugged USB device is back at once.)
* **Health.** :class:`HealthTracker` keeps state (``connecting``/``up``/``down``, plus
  ``stopped`` and, for a finished log, ``done``), when it changed, the last sentence time, a
  sliding sentence rate, accepted / ignored (not decoded: a type we do not decode) / no-data
  (null sentences such as ``$GPHDT,,T``) / rejected-by-reason (malformed: framing drops under
  ``framing.<reason>``, parse rejects under their reason key) counts and the last error.
  :meth:`Source.health` returns it as a JSON-able dict.
* **Delivery.** Every framed line becomes one :class:`Received` handed to the sink (a plain
  callable the runtime gives, e.g. ``queue.put_nowait``), whatever the parse result; a sink
  that raises is logged and counted, never allowed to kill the source.

Why one file (for now): ``Source`` and ``Link`` are the device contract, and what every source
shares (backoff, health, delivery of ``Received``) is the contract's own behaviour; a driver
reads this one module to know what it gets (docs/devices.md, ``_template.py``).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import random
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from app.configbase import Role as Role
from app.nmea.framing import DEFAULT_MAX_LEN, Framer
from app.nmea.parse import parse
from app.nmea.sentences import NoData as NullSentence
from app.nmea.sentences import ParseResult, Rejected, Unknown

log = logging.getLogger("satcompass.devices")

ROLES: tuple[Role, ...] = ("compass", "gps", "acu")
State = Literal["connecting", "up", "down", "stopped", "done"]


@dataclass(frozen=True, slots=True)
class Received:
    """One line a source received, as the runtime gets it.

    ``raw_line`` is the NMEA line without CR LF, exactly as framed (for gpsd and poll-based ACU
    sources: the NMEA sentence equivalent to what the device reported, so it records and
    replays like any other); ``result`` is ``parse(raw_line)``: a typed sentence,
    :class:`~app.nmea.sentences.NoData` (a null sentence),
    :class:`~app.nmea.sentences.Unknown` or :class:`~app.nmea.sentences.Rejected`.
    """

    t_received: float  # wall clock (time.time()) when the line was complete
    role: Role
    source_name: str
    raw_line: str
    result: ParseResult


Sink = Callable[[Received], object]


class _ReceivedDraft:
    """Received's slots (Python lays slots out by name): the same layout, so a draft can be
    given Received's class once filled in (see :func:`_received`)."""

    __slots__ = ("raw_line", "result", "role", "source_name", "t_received")
    t_received: float
    role: Role
    source_name: str
    raw_line: str
    result: ParseResult


_new_object = object.__new__


def _received(
    t_received: float, role: Role, source_name: str, raw_line: str, result: ParseResult
) -> Received:
    """Exactly ``Received(t_received, role, source_name, raw_line, result)``, about four times
    faster (once per line): the frozen dataclass's ``__init__`` stores each field through
    ``object.__setattr__``; here the interpreter's own slot stores fill a draft of the same
    layout, which then becomes a Received (still frozen, equal, hashable)."""
    o = _new_object(_ReceivedDraft)
    o.t_received = t_received
    o.role = role
    o.source_name = source_name
    o.raw_line = raw_line
    o.result = result
    o.__class__ = Received  # type: ignore[assignment]
    return o  # type: ignore[return-value]


class NoData(Exception):
    """A link stayed open but silent for longer than the no-data timeout."""


class LinkClosed(Exception):
    """The peer closed the link (end of stream)."""


class Finished(Exception):
    """The source has nothing more to deliver (a log file played to its end)."""


# ------------------------------------------------------------------------------------------------
# Backoff


@dataclass(slots=True)
class Backoff:
    """Exponential backoff with "equal jitter": attempt *n* waits between half and all of
    ``min(cap_s, initial_s * factor**n)``."""

    initial_s: float = 0.25
    cap_s: float = 30.0
    factor: float = 2.0
    attempt: int = 0
    rng: random.Random | None = None

    def next_delay(self) -> float:
        exp = min(self.attempt, 64)
        ceiling = min(self.cap_s, self.initial_s * self.factor**exp)
        self.attempt += 1
        r = (self.rng or _RNG).random()
        return ceiling / 2.0 + r * ceiling / 2.0

    def reset(self) -> None:
        self.attempt = 0


_RNG = random.Random()
_floor = math.floor


# ------------------------------------------------------------------------------------------------
# Health


class _Rate:
    """Sentences per second over a sliding window of whole seconds."""

    __slots__ = ("_buckets", "_window")

    def __init__(self, window_s: int = 10) -> None:
        self._window = window_s
        self._buckets: dict[int, int] = {}

    def add(self, t: float) -> None:
        k = math.floor(t)
        b = self._buckets
        b[k] = b.get(k, 0) + 1
        if len(b) > self._window + 2:
            for old in [s for s in b if s <= k - self._window - 1]:
                del b[old]

    def per_s(self, now: float) -> float:
        k = math.floor(now)
        # the current second is partial: count it, and span window-1 whole seconds before it
        lo = k - self._window + 1
        n = sum(c for s, c in self._buckets.items() if lo <= s <= k)
        span = (self._window - 1) + (now - k)
        return n / span if span > 0 else 0.0


class HealthTracker:
    """The mutable health record of one source."""

    def __init__(self, name: str, role: Role | None, kind: str, clock: Callable[[], float]):
        self.name = name
        self.role = role
        self.kind = kind
        self._clock = clock
        self.state: State = "connecting"
        self.since = clock()
        self.last_sentence_t: float | None = None
        self.accepted = 0
        self.ignored = 0  # not decoded: well-formed sentences of a type we do not decode
        self.no_data = 0  # null sentences: a type we decode, every data field empty
        self.rejected: dict[str, int] = {}
        self.last_error: str | None = None
        self.last_error_t: float | None = None
        self.connects = 0
        self.open_attempts = 0
        self.bytes_in = 0
        self.bytes_out = 0
        self.writes_dropped = 0
        self.sink_errors = 0
        self.detail: dict[str, Any] = {}
        self._rate = _Rate()

    def set_state(self, state: State) -> None:
        if state != self.state:
            self.state = state
            self.since = self._clock()
            if state == "up":
                self.connects += 1

    def error(self, text: str) -> None:
        self.last_error = text
        self.last_error_t = self._clock()

    def count(self, t: float, result: ParseResult) -> None:
        if isinstance(result, Rejected):
            self.rejected[result.reason] = self.rejected.get(result.reason, 0) + 1
        elif isinstance(result, Unknown):
            self.ignored += 1
        elif isinstance(result, NullSentence):
            self.no_data += 1
        else:
            self.accepted += 1
            self.last_sentence_t = t
            # self._rate.add(t) without the call (once per sentence): the common case is a
            # sentence in a second that already has a bucket
            rate = self._rate
            k = _floor(t)
            b = rate._buckets
            n = b.get(k)
            if n is not None:
                b[k] = n + 1
            else:
                rate.add(t)

    def drop(self, reason: str, n: int) -> None:
        key = f"framing.{reason}"
        self.rejected[key] = self.rejected.get(key, 0) + n

    def as_dict(self) -> dict[str, Any]:
        now = self._clock()
        return {
            "name": self.name,
            "role": self.role,
            "kind": self.kind,
            "state": self.state,
            "since": self.since,
            "last_sentence_t": self.last_sentence_t,
            "rate_per_s": round(self._rate.per_s(now), 3),
            "accepted": self.accepted,
            "ignored": self.ignored,
            "no_data": self.no_data,
            "rejected": dict(sorted(self.rejected.items())),
            "rejected_total": sum(self.rejected.values()),
            "last_error": self.last_error,
            "last_error_t": self.last_error_t,
            "connects": self.connects,
            "open_attempts": self.open_attempts,
            "bytes_in": self.bytes_in,
            "bytes_out": self.bytes_out,
            "writes_dropped": self.writes_dropped,
            "sink_errors": self.sink_errors,
            "detail": dict(self.detail),
        }


# ------------------------------------------------------------------------------------------------
# Links


OnData = Callable[[bytes, str], None]


class Link(ABC):
    """One open connection of a transport."""

    @abstractmethod
    async def pump(self, on_data: OnData, no_data_timeout_s: float) -> None:
        """Deliver incoming bytes to ``on_data(data, stream_key)`` until the link ends.

        Raises :class:`LinkClosed` at end of stream, :class:`NoData` after
        ``no_data_timeout_s`` of silence (when > 0), ``OSError`` on an I/O failure."""

    @abstractmethod
    async def write(self, data: bytes) -> None:
        """Send bytes to the device (raise ``OSError`` if that cannot be done)."""

    @abstractmethod
    async def close(self) -> None:
        """Close without waiting long for the peer (a stale handle must not hang us)."""


WRITE_BUFFER_LIMIT = 64 * 1024  # bytes queued for a peer that is not reading: give up writing


class ProtocolLink(asyncio.Protocol, Link):
    """A link that is its own asyncio protocol (serial port, TCP client, TCP server peer).

    Bytes are handed on from ``data_received`` directly (no task switch per chunk). The no-data
    timeout is one timer per timeout period, not one per chunk: each chunk only stores its
    arrival time, and the timer re-arms itself for the remainder when data came meanwhile.
    """

    def __init__(
        self, key: str = "", on_end: Callable[[ProtocolLink, Exception], None] | None = None
    ):
        self.key = key
        self.on_end = on_end
        self.transport: asyncio.BaseTransport | None = None
        self._loop = asyncio.get_running_loop()
        self._ended: asyncio.Future[None] = self._loop.create_future()
        self._lost: asyncio.Future[None] = self._loop.create_future()
        self._on_data: OnData | None = None
        self._pending: list[bytes] = []
        self._last = self._loop.time()
        self._timeout = 0.0
        self._timer: asyncio.TimerHandle | None = None

    # -- asyncio.Protocol -----------------------------------------------------------------------

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport
        self._last = self._loop.time()

    def data_received(self, data: bytes) -> None:
        self._last = self._loop.time()
        if self._on_data is None:
            self._pending.append(data)
        else:
            self._on_data(data, self.key)

    def eof_received(self) -> bool:
        self._end(LinkClosed("closed by peer"))
        return False

    def connection_lost(self, exc: Exception | None) -> None:
        self._end(exc if exc is not None else LinkClosed("closed by peer"))
        if not self._lost.done():
            self._lost.set_result(None)

    # -- Link -------------------------------------------------------------------------------------

    def attach(self, on_data: OnData, no_data_timeout_s: float) -> None:
        """Start delivering (what arrived before is delivered now) and arm the timeout."""
        self._on_data = on_data
        pending, self._pending = self._pending, []
        for data in pending:
            on_data(data, self.key)
        if no_data_timeout_s > 0 and not self._ended.done():
            self._timeout = no_data_timeout_s
            self._timer = self._loop.call_at(self._last + no_data_timeout_s, self._check)

    async def pump(self, on_data: OnData, no_data_timeout_s: float) -> None:
        self.attach(on_data, no_data_timeout_s)
        await asyncio.shield(self._ended)

    def _check(self) -> None:
        due = self._last + self._timeout
        if self._loop.time() >= due:
            self._timer = None
            self._end(NoData(f"no data for {self._timeout:g} s"))
        else:
            self._timer = self._loop.call_at(due, self._check)

    def _end(self, exc: Exception) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        if not self._ended.done():
            self._ended.set_exception(exc)
            self._ended.exception()  # mark retrieved: a peer link is never awaited
            if self.on_end is not None:
                self.on_end(self, exc)

    async def write(self, data: bytes) -> None:
        t = self.transport
        if t is None or t.is_closing() or self._ended.done():
            raise ConnectionError("link closed")
        # duck-typed: uvloop's transports (uvicorn's default loop) do not subclass
        # asyncio.WriteTransport, so an isinstance check would refuse every write there
        if t.get_write_buffer_size() > WRITE_BUFFER_LIMIT:  # type: ignore[attr-defined]
            raise ConnectionError("peer is not reading: write buffer full")
        t.write(data)  # type: ignore[attr-defined]

    async def close(self) -> None:
        self._end(LinkClosed("closed"))
        t = self.transport
        if t is None:
            return
        if not t.is_closing():  # closing twice makes serial_asyncio_fast fail in a task
            with contextlib.suppress(Exception):
                t.abort()  # type: ignore[attr-defined]
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(1.0):
                await asyncio.shield(self._lost)


# ------------------------------------------------------------------------------------------------
# Source


class Source(ABC):
    """One device source. Subclasses implement :meth:`_open` (and :meth:`_on_data` if they do
    not carry NMEA lines); the base does reconnect, recycling, health and delivery.

    The runtime starts a source with :meth:`start` (or awaits :meth:`run` in its own task) and
    ends it with :meth:`stop`. :meth:`write` sends bytes back over the current link.
    """

    kind: str = "?"  # the configuration's kind; a class attribute, per instance for poll ACUs

    def __init__(
        self,
        name: str,
        role: Role | None,
        sink: Sink,
        *,
        no_data_timeout_s: float = 10.0,
        backoff: Backoff | None = None,
        open_timeout_s: float = 5.0,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.name = name
        self.role = role
        self.sink = sink
        self.no_data_timeout_s = no_data_timeout_s
        self.backoff = backoff or Backoff()
        self.open_timeout_s = open_timeout_s
        self.clock = clock
        self._health = HealthTracker(name, role, self.kind, clock)
        self._link: Link | None = None
        self._task: asyncio.Task[None] | None = None
        self._stopping = False
        self._got_data = False

    # -- public -----------------------------------------------------------------------------------

    def health(self) -> dict[str, Any]:
        """A JSON-able snapshot (see docs/devices.md for the keys)."""
        return self._health.as_dict()

    @property
    def state(self) -> State:
        return self._health.state

    @property
    def is_up(self) -> bool:
        return self._link is not None and self._health.state == "up"

    def start(self) -> asyncio.Task[None]:
        """Run the source in a task of the running loop; returns the task."""
        if self._task is None or self._task.done():
            self._stopping = False
            self._task = asyncio.get_running_loop().create_task(
                self.run(), name=f"source:{self.name}"
            )
        return self._task

    async def stop(self) -> None:
        """Stop reconnecting, close the link, wait for the task to end."""
        self._stopping = True
        task = self._task
        if task is not None and not task.done():
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._task = None
        if self._health.state != "done":
            self._health.set_state("stopped")

    async def write(self, data: bytes) -> bool:
        """Send bytes to the device over the current link. Returns False (and counts a dropped
        write) when the link is down or the write fails; never raises for I/O trouble."""
        link = self._link
        if link is None:
            self._health.writes_dropped += 1
            return False
        try:
            await link.write(data)
        except (OSError, TimeoutError, RuntimeError, ConnectionError) as e:
            self._health.writes_dropped += 1
            self._health.error(f"write: {_describe(e)}")
            return False
        self._health.bytes_out += len(data)
        return True

    async def write_heading(self, heading_deg: float, nmea: bytes) -> bool:
        """Send the corrected heading back to the device. NMEA-speaking devices get ``nmea``
        (e.g. ``b"$HEHDT,123.4,T*hh\\r\\n"``); a poll-based ACU overrides this with its own
        heading command."""
        return await self.write(nmea)

    async def run(self) -> None:
        """Open, pump, recycle, reconnect, until :meth:`stop` (or the source finishes)."""
        h = self._health
        try:
            while not self._stop_requested():
                h.set_state("connecting")
                h.open_attempts += 1
                try:
                    async with asyncio.timeout(self.open_timeout_s):
                        link = await self._open()
                except Finished as e:
                    h.error(str(e))
                    h.set_state("done")
                    return
                except Exception as e:  # OSError, TimeoutError, ValueError; a defect is logged
                    if not isinstance(e, OSError | TimeoutError | ValueError):
                        log.exception("source %s: open failed unexpectedly", self.name)
                    h.error(f"open: {_describe(e)}")
                    h.set_state("down")
                    await self._wait_retry(self.backoff.next_delay())
                    continue
                self._link = link
                self._got_data = False
                self._session_started()
                h.set_state("up")
                immediate = False
                try:
                    await self._session(link)
                    h.error("session ended")
                except Finished as e:
                    h.error(str(e))
                    h.set_state("done")
                    return
                except NoData as e:
                    h.error(str(e))
                    immediate = True  # reopen at once: the handle may be stale, not the device
                except LinkClosed as e:
                    h.error(str(e))
                except (OSError, TimeoutError, ValueError) as e:
                    h.error(_describe(e))
                except Exception as e:  # a defect: logged, and the source carries on
                    log.exception("source %s: session failed unexpectedly", self.name)
                    h.error(f"internal: {_describe(e)}")
                finally:
                    self._link = None
                    await link.close()
                    self._session_ended()
                if self._stop_requested():
                    break
                h.set_state("down")
                if self._got_data:
                    self.backoff.reset()
                if immediate:
                    await asyncio.sleep(0)
                else:
                    await self._wait_retry(self.backoff.next_delay())
        finally:
            self._link = None
            if h.state not in ("done",):
                h.set_state("stopped")

    def _stop_requested(self) -> bool:
        return self._stopping

    # -- for transports ---------------------------------------------------------------------------

    @abstractmethod
    async def _open(self) -> Link:
        """Open one connection (raise OSError/TimeoutError/ValueError if not possible)."""

    async def _session(self, link: Link) -> None:
        """Run one connection until it ends (raises LinkClosed / NoData / OSError)."""
        await link.pump(self._on_bytes, self.no_data_timeout_s)

    async def _wait_retry(self, delay: float) -> None:
        """Wait before the next open (a transport may wake earlier, e.g. on hotplug)."""
        await asyncio.sleep(delay)

    def _session_started(self) -> None:  # noqa: B027 - an optional hook
        """Hook: a new link is up (reset per-connection state here)."""

    def _session_ended(self) -> None:  # noqa: B027 - an optional hook
        """Hook: the link is gone."""

    def _on_bytes(self, data: bytes, key: str) -> None:
        self._health.bytes_in += len(data)
        self._got_data = True
        self._on_data(data, key)

    @abstractmethod
    def _on_data(self, data: bytes, key: str) -> None:
        """Bytes arrived on stream ``key`` of the current link."""

    def _deliver(self, raw_line: str, result: ParseResult, role: Role | None = None) -> None:
        """Count and hand one line to the sink."""
        t = self.clock()
        self._health.count(t, result)
        r = role or self.role
        if r is None:  # pragma: no cover - guarded by config validation
            return
        try:
            self.sink(_received(t, r, self.name, raw_line, result))
        except Exception:
            self._health.sink_errors += 1
            log.exception("source %s: sink failed", self.name)


class LineSource(Source):
    """A source whose device speaks NMEA lines: frames bytes per stream and parses each line."""

    def __init__(
        self,
        name: str,
        role: Role | None,
        sink: Sink,
        *,
        allow_no_checksum: bool = False,
        max_len: int = DEFAULT_MAX_LEN,
        **kw: Any,
    ) -> None:
        super().__init__(name, role, sink, **kw)
        self.allow_no_checksum = allow_no_checksum
        self.max_len = max_len
        self._framers: dict[str, Framer] = {}
        self._seen_drops: dict[str, dict[str, int]] = {}

    def _session_started(self) -> None:
        self._framers.clear()
        self._seen_drops.clear()

    def _forget_stream(self, key: str) -> None:
        self._framers.pop(key, None)
        self._seen_drops.pop(key, None)

    def _on_data(self, data: bytes, key: str) -> None:
        framer = self._framers.get(key)
        if framer is None:
            framer = self._framers[key] = Framer(self.max_len)
            self._seen_drops[key] = {}
        lines = framer.feed(data)
        if framer.dropped:
            self._count_drops(key, framer)
        self._deliver_lines(lines)

    def _count_drops(self, key: str, framer: Framer) -> None:
        seen = self._seen_drops[key]
        if framer.dropped != seen:
            for reason, n in framer.dropped.items():
                d = n - seen.get(reason, 0)
                if d:
                    self._health.drop(reason, d)
            self._seen_drops[key] = dict(framer.dropped)

    def _deliver_lines(self, lines: list[str]) -> None:
        """Parse, count and hand each line to the sink: :meth:`_deliver` for every line, with
        its lookups made once per chunk (this runs for every line a device sends)."""
        anc = self.allow_no_checksum
        clock, count, sink, name, role = (
            self.clock,
            self._health.count,
            self.sink,
            self.name,
            self.role,
        )
        for line in lines:
            result = parse(line, allow_no_checksum=anc)
            t = clock()
            count(t, result)
            if role is None:  # pragma: no cover - guarded by config validation
                continue
            try:
                sink(_received(t, role, name, line, result))
            except Exception:
                self._health.sink_errors += 1
                log.exception("source %s: sink failed", name)


def _describe(e: BaseException) -> str:
    if isinstance(e, TimeoutError) and not str(e):
        return "timed out"
    text = str(e) or type(e).__name__
    return text.splitlines()[0] if text else type(e).__name__
