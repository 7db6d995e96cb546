"""The connection guard: what uvicorn's HTTP protocol does not bound, bounded here.

uvicorn (httptools protocol) arms no timer between a connection being accepted and its request
headers being complete, and none while a body is read: a client that sends a request line and
nothing more holds a file descriptor forever. Nor does it bound the size or the number of header
lines (httptools buffers a header of any length). This module subclasses uvicorn's
:class:`HttpToolsProtocol` and adds, per connection:

- a header deadline: from the connection (or the end of the previous response on a kept-alive
  connection) to the end of the request headers, ``header_timeout_s``; then ``408`` and close;
- a body deadline: from the end of the headers to the end of the request body,
  ``body_timeout_s``; then the connection is closed (the application sees a disconnect);
- at most ``max_header_bytes`` of request line and headers and ``max_headers`` header lines;
  then ``431`` and close;

and across connections (one :class:`Guard` per server):

- at most ``max_connections`` open in total and ``max_connections_per_address`` from one
  address. When a cap is reached, the oldest connection that is *waiting* (no request in
  progress: still sending its headers, or idle between requests) is closed to make room; only
  when every connection is in a request is the new one refused (``503`` and close). A flood of
  half-open connections therefore cannot keep out a client that sends its request at once.

The idle keep-alive timeout is uvicorn's own (``timeout_keep_alive``); WebSocket connections
keep their slot until they close. Everything here runs on the event loop thread.
"""

from __future__ import annotations

import asyncio
import logging
import re
import time
from dataclasses import dataclass
from typing import Any, ClassVar

from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

log = logging.getLogger("satcompass.guard")

_LOG_EVERY_S = 60.0


@dataclass(frozen=True, slots=True)
class Limits:
    header_timeout_s: float = 10.0
    body_timeout_s: float = 30.0
    keep_alive_s: float = 5.0
    max_header_bytes: int = 32 * 1024
    max_headers: int = 100
    max_connections: int = 1000
    max_connections_per_address: int = 200


def _response(status: bytes) -> bytes:
    return (
        b"HTTP/1.1 " + status + b"\r\ncontent-type: text/plain; charset=utf-8\r\n"
        b"content-length: " + str(len(status)).encode() + b"\r\nconnection: close\r\n\r\n" + status
    )


_408 = _response(b"408 Request Timeout")
_431 = _response(b"431 Request Header Fields Too Large")
_503 = _response(b"503 Service Unavailable")


class Guard:
    """The connection counts of one server, and the connections that may be closed for room."""

    def __init__(self, limits: Limits) -> None:
        self.limits = limits
        self.total = 0
        self.per_address: dict[str, int] = {}
        # waiting connections, oldest first (dicts keep insertion order)
        self.waiting: dict[GuardedProtocol, None] = {}
        self.waiting_by_address: dict[str, dict[GuardedProtocol, None]] = {}
        self.counts = {"refused": 0, "evicted": 0, "header_timeout": 0, "body_timeout": 0,
                       "too_large": 0}  # fmt: skip
        self._logged = dict(self.counts)
        self._log_at = 0.0

    def admit(self, address: str) -> bool:
        lim = self.limits
        if self.per_address.get(address, 0) >= lim.max_connections_per_address and not self._evict(
            self.waiting_by_address.get(address)
        ):
            self.count("refused")
            return False
        if self.total >= lim.max_connections and not self._evict(self.waiting):
            self.count("refused")
            return False
        self.total += 1
        self.per_address[address] = self.per_address.get(address, 0) + 1
        return True

    def release(self, address: str) -> None:
        self.total -= 1
        n = self.per_address[address] - 1
        if n:
            self.per_address[address] = n
        else:
            del self.per_address[address]

    def wait(self, proto: GuardedProtocol, address: str) -> None:
        self.waiting[proto] = None
        self.waiting_by_address.setdefault(address, {})[proto] = None

    def unwait(self, proto: GuardedProtocol, address: str) -> None:
        self.waiting.pop(proto, None)
        by = self.waiting_by_address.get(address)
        if by is not None:
            by.pop(proto, None)
            if not by:
                del self.waiting_by_address[address]

    def _evict(self, waiting: dict[GuardedProtocol, None] | None) -> bool:
        if not waiting:
            return False
        next(iter(waiting)).guard_close(None)
        self.count("evicted")
        return True

    def count(self, what: str) -> None:
        self.counts[what] += 1
        now = time.monotonic()
        if now >= self._log_at:  # one summary line a minute at most, however hard the flood
            self._log_at = now + _LOG_EVERY_S
            delta = {k: v - self._logged[k] for k, v in self.counts.items() if v != self._logged[k]}
            self._logged = dict(self.counts)
            log.warning(
                "connection guard: %s (open %d of %d)",
                ", ".join(f"{k} {v}" for k, v in delta.items()),
                self.total,
                self.limits.max_connections,
            )


class GuardedProtocol(HttpToolsProtocol):
    """uvicorn's httptools protocol with the deadlines, size limits and caps of :class:`Guard`.
    Made per server by :func:`protocol_class` (the guard is a class attribute: uvicorn builds
    protocols from a class)."""

    guard: ClassVar[Guard]

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._g_address: str | None = None  # set when admitted
        self._g_timer: asyncio.TimerHandle | None = None
        self._g_in_headers = True
        self._g_header_bytes = 0
        self._g_parsed = 0
        self._g_headers = 0
        self._g_reject: bytes | None = None

    # ------------------------------------------------------------------ the connection

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        peer = transport.get_extra_info("peername")
        address = str(peer[0]) if isinstance(peer, tuple) and peer else "?"
        if not self.guard.admit(address):
            assert isinstance(transport, asyncio.WriteTransport)
            transport.write(_503)
            transport.close()
            return
        self._g_address = address
        super().connection_made(transport)  # type: ignore[arg-type]
        self._g_waiting(self.guard.limits.header_timeout_s, _408, "header_timeout")

    def connection_lost(self, exc: Exception | None) -> None:
        if self._g_address is None:  # refused (never admitted), or already released
            if self.transport is not None:
                super().connection_lost(exc)
            return
        self._g_release()
        super().connection_lost(exc)

    def _g_release(self) -> None:
        address = self._g_address
        if address is None:
            return
        self._g_address = None
        self._g_cancel()
        self.guard.unwait(self, address)
        self.guard.release(address)

    def guard_close(self, reply: bytes | None) -> None:
        """Close now and give the slot back at once (a refused or evicted connection)."""
        self._g_release()
        if self.transport is not None and not self.transport.is_closing():
            if reply is not None:
                self.transport.write(reply)
                self.transport.close()
            else:
                self.transport.abort()

    # ------------------------------------------------------------------ deadlines

    def _g_cancel(self) -> None:
        if self._g_timer is not None:
            self._g_timer.cancel()
            self._g_timer = None

    def _g_arm(self, seconds: float, reply: bytes | None, what: str) -> None:
        self._g_cancel()
        self._g_timer = self.loop.call_later(seconds, self._g_expired, reply, what)

    def _g_expired(self, reply: bytes | None, what: str) -> None:
        self._g_timer = None
        self.guard.count(what)
        self.guard_close(reply)

    def _g_waiting(self, seconds: float, reply: bytes | None, what: str) -> None:
        """No request in progress: the header deadline runs and the slot may be taken."""
        self._g_in_headers = True
        self._g_header_bytes = 0
        self._g_parsed = 0
        self._g_headers = 0
        self._g_arm(seconds, reply, what)
        if self._g_address is not None:
            self.guard.wait(self, self._g_address)

    # ------------------------------------------------------------------ uvicorn's hooks

    def data_received(self, data: bytes) -> None:
        if self._g_address is None:
            return
        if self._g_in_headers:
            self._g_header_bytes += len(data)
        super().data_received(data)
        if (
            self._g_in_headers
            and self._g_header_bytes > self.guard.limits.max_header_bytes
            and self._g_address is not None
        ):
            self._g_too_large()

    def _g_too_large(self) -> None:
        self.guard.count("too_large")
        self.guard_close(_431)

    def on_message_begin(self) -> None:
        super().on_message_begin()
        self._g_parsed = 0  # per request (a pipelined one too)
        self._g_headers = 0

    def on_url(self, url: bytes) -> None:
        self._g_parsed += len(url)
        super().on_url(url)

    def on_header(self, name: bytes, value: bytes) -> None:
        # the parsed size is checked here too: the end of the headers may come in the same read
        self._g_headers += 1
        self._g_parsed += len(name) + len(value) + 4
        lim = self.guard.limits
        if self._g_headers > lim.max_headers or self._g_parsed > lim.max_header_bytes:
            self._g_reject = _431
            raise ValueError("header limits")  # httptools: a parser error, below
        super().on_header(name, value)

    def send_400_response(self, msg: str) -> None:
        if self._g_reject is not None:  # our own refusal, raised in a parser callback
            self._g_too_large()
            return
        super().send_400_response(msg)

    def on_headers_complete(self) -> None:
        self._g_in_headers = False
        if self._g_address is not None:
            self.guard.unwait(self, self._g_address)
        self._g_arm(self.guard.limits.body_timeout_s, None, "body_timeout")
        super().on_headers_complete()

    def on_message_complete(self) -> None:
        self._g_cancel()
        super().on_message_complete()

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if self.transport is not None and not self.transport.is_closing() and not self.pipeline:
            # idle: uvicorn's keep-alive timer runs; ours bounds a next request begun slowly
            self._g_waiting(self.guard.limits.header_timeout_s, None, "header_timeout")

    def handle_websocket_upgrade(self) -> None:
        self._g_cancel()
        address = self._g_address
        if address is not None:
            self.guard.unwait(self, address)
            self._g_address = None  # the slot moves to the WebSocket protocol
        super().handle_websocket_upgrade()
        if address is None:
            return
        ws = self.transport.get_protocol()
        ws_lost = ws.connection_lost
        guard = self.guard

        def connection_lost(exc: Exception | None) -> None:
            guard.release(address)
            ws_lost(exc)

        ws.connection_lost = connection_lost  # type: ignore[method-assign]


def protocol_class(limits: Limits) -> type[GuardedProtocol]:
    """A protocol class for one uvicorn server, with its own :class:`Guard`."""
    return type("GuardedProtocol", (GuardedProtocol,), {"guard": Guard(limits)})


class RedactTokens(logging.Filter):
    """Tokens out of log lines: uvicorn logs a WebSocket's path with its query string."""

    _TOKEN = re.compile(r"((?:^|[?&;])(?:token|access_token)=)[^&\s\"]*", re.IGNORECASE)

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.args, tuple):
            record.args = tuple(
                self._TOKEN.sub(r"\1[redacted]", a) if isinstance(a, str) else a
                for a in record.args
            )
        if isinstance(record.msg, str) and "token=" in record.msg.lower():
            record.msg = self._TOKEN.sub(r"\1[redacted]", record.msg)
        return True
