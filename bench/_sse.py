"""Live-stream clients for the benchmarks, in their own process:

    python -m bench._sse BASE_URL TOKEN N [MAX_SECONDS]

Opens ``N`` keep-reading ``GET /api/v1/stream`` connections (Server-Sent Events, bearer token)
to a satcompass on 127.0.0.1, prints ``ready N`` once every one has its ``200`` and its first
event, reads until its standard input closes (or ``MAX_SECONDS``, default 900, pass), then
prints one JSON line: clients, connected, events (by kind), bytes, errors. Plain asyncio sockets,
so the clients cost the machine little next to the server they load.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import sys
import threading
from collections import Counter
from urllib.parse import urlsplit


class Client:
    def __init__(self) -> None:
        self.connected = False
        self.first_event = asyncio.Event()
        self.events: Counter[str] = Counter()
        self.bytes = 0
        self.error: str | None = None


async def one(host: str, port: int, token: str, c: Client) -> None:
    try:
        reader, writer = await asyncio.open_connection(host, port)
        writer.write(
            (
                f"GET /api/v1/stream HTTP/1.1\r\nHost: {host}:{port}\r\n"
                f"Authorization: Bearer {token}\r\nAccept: text/event-stream\r\n\r\n"
            ).encode()
        )
        await writer.drain()
        head = await reader.readuntil(b"\r\n\r\n")
        status = head.split(b"\r\n", 1)[0]
        if b" 200 " not in status + b" ":
            c.error = status.decode(errors="replace")
            return
        c.connected = True
        buf = b""
        while True:
            data = await reader.read(65536)
            if not data:
                c.error = c.error or "closed by server"
                return
            c.bytes += len(data)
            buf += data
            *lines, buf = buf.split(b"\n")
            for line in lines:
                if line.startswith(b"event:"):
                    c.events[line[6:].strip().decode(errors="replace")] += 1
                    c.first_event.set()
    except (OSError, asyncio.IncompleteReadError, asyncio.LimitOverrunError) as e:
        c.error = f"{type(e).__name__}: {e}"
    finally:
        c.first_event.set()


async def main_async(base: str, token: str, n: int, max_s: float) -> dict[str, object]:
    u = urlsplit(base)
    host, port = u.hostname or "127.0.0.1", u.port or 80
    clients = [Client() for _ in range(n)]
    tasks = [asyncio.create_task(one(host, port, token, c)) for c in clients]
    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(asyncio.gather(*(c.first_event.wait() for c in clients)), 30)
    print(f"ready {sum(c.connected for c in clients)}", flush=True)
    loop = asyncio.get_running_loop()
    done = asyncio.Event()

    def watch_stdin() -> None:
        sys.stdin.read()  # until the parent closes our standard input
        loop.call_soon_threadsafe(done.set)

    threading.Thread(target=watch_stdin, daemon=True).start()
    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(done.wait(), max_s)
    for t in tasks:
        t.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    events: Counter[str] = Counter()
    for c in clients:
        events.update(c.events)
    errors = [c.error for c in clients if c.error]
    return {
        "clients": n,
        "connected": sum(c.connected for c in clients),
        "events": dict(events),
        "bytes": sum(c.bytes for c in clients),
        "errors": errors[:5],
        "error_count": len(errors),
    }


def main(argv: list[str]) -> int:
    base, token, n = argv[0], argv[1], int(argv[2])
    max_s = float(argv[3]) if len(argv) > 3 else 900.0
    result = asyncio.run(main_async(base, token, n, max_s))
    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
