"""The measuring floor for ``bench.api_load``, in its own process:

    python -m bench._rawhttp

A trivial HTTP/1.1 keep-alive server on 127.0.0.1 (plain asyncio protocol on uvloop when
present) that answers every request with ``{}``; prints ``port P``, serves until its standard
input closes. What the load generator measures against it is the cost of the generator, the
loopback and this machine's scheduling, not of any web framework.
"""

from __future__ import annotations

import asyncio
import contextlib
import sys
import threading
from typing import Any

RESPONSE = b"HTTP/1.1 200 OK\r\nContent-Length: 2\r\nContent-Type: application/json\r\n\r\n{}"


class _Protocol(asyncio.Protocol):
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport: Any = transport  # uvloop's transports are not asyncio.Transport
        self.buf = b""

    def data_received(self, data: bytes) -> None:
        self.buf += data
        while b"\r\n\r\n" in self.buf:
            _, _, self.buf = self.buf.partition(b"\r\n\r\n")
            self.transport.write(RESPONSE)


async def main_async() -> None:
    loop = asyncio.get_running_loop()
    server = await loop.create_server(_Protocol, "127.0.0.1", 0)
    print(f"port {server.sockets[0].getsockname()[1]}", flush=True)
    done = asyncio.Event()

    def watch_stdin() -> None:
        sys.stdin.read()
        loop.call_soon_threadsafe(done.set)

    threading.Thread(target=watch_stdin, daemon=True).start()
    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(done.wait(), 900)
    server.close()


def main() -> int:
    runner = asyncio.run
    with contextlib.suppress(ImportError):
        import uvloop

        runner = uvloop.run
    runner(main_async())
    return 0


if __name__ == "__main__":
    sys.exit(main())
