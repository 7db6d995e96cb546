"""HTTP/1.1 keep-alive load generator for the benchmarks, in its own process:

    python -m bench._loadgen URL TOKEN --mode closed --conns 16 --seconds 10
    python -m bench._loadgen URL TOKEN --mode open --rate 500 --seconds 20 --conns 32

``closed``: every connection sends its next request as soon as the last answer is in (the peak
rate the server sustains). ``open``: requests are due at a fixed rate whatever the server does
(``rate`` per second, spread evenly), each taken by a free keep-alive connection; latency counts
from when the request was *due*, so a stalled server cannot hide its stall by slowing the
generator (no coordinated omission). Prints one JSON line: requests, ok, errors (by kind),
achieved rate, latency p50/p99/max in ms. Raw asyncio sockets on uvloop when present, so the
generator costs far less than the server it loads. Bounded: ``--seconds`` and ``--max-requests``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import sys
import time
from collections import Counter
from urllib.parse import urlsplit


class Conn:
    def __init__(self, host: str, port: int, request: bytes) -> None:
        self.host, self.port, self.request = host, port, request
        self.reader: asyncio.StreamReader | None = None
        self.writer: asyncio.StreamWriter | None = None

    async def open(self) -> None:
        self.reader, self.writer = await asyncio.open_connection(self.host, self.port)

    async def call(self) -> int:
        """One request; returns the status code (raises on connection trouble)."""
        if self.writer is None:
            await self.open()
        assert self.reader is not None and self.writer is not None
        self.writer.write(self.request)
        head = await self.reader.readuntil(b"\r\n\r\n")
        status = int(head[9:12])
        length = 0
        close = chunked = False
        for line in head.split(b"\r\n")[1:]:
            name, _, value = line.partition(b":")
            n = name.strip().lower()
            if n == b"content-length":
                length = int(value)
            elif n == b"connection" and value.strip().lower() == b"close":
                close = True
            elif n == b"transfer-encoding" and b"chunked" in value.lower():
                chunked = True
        if chunked:
            while True:
                size = int((await self.reader.readuntil(b"\r\n")).split(b";")[0], 16)
                await self.reader.readexactly(size + 2)
                if size == 0:
                    break
        elif length:
            await self.reader.readexactly(length)
        if close:
            self.close()
        return status

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
        self.reader = self.writer = None


def _summary(lat_ns: list[int]) -> dict[str, float | None]:
    v = sorted(lat_ns)
    n = len(v)
    if not n:
        return {"p50_ms": None, "p90_ms": None, "p99_ms": None, "max_ms": None}

    def q(p: float) -> float:
        return round(v[min(n - 1, max(0, round(p * n + 0.5) - 1))] / 1e6, 3)

    return {"p50_ms": q(0.5), "p90_ms": q(0.9), "p99_ms": q(0.99), "max_ms": round(v[-1] / 1e6, 3)}


async def run(args: argparse.Namespace) -> dict[str, object]:
    u = urlsplit(args.url)
    host, port = u.hostname or "127.0.0.1", u.port or 80
    path = (u.path or "/") + (f"?{u.query}" if u.query else "")
    request = (
        f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\nAuthorization: Bearer {args.token}\r\n"
        "Accept: application/json\r\n\r\n"
    ).encode()
    conns = [Conn(host, port, request) for _ in range(args.conns)]
    await asyncio.gather(*(c.open() for c in conns))
    lat: list[int] = []
    errors: Counter[str] = Counter()
    ok = 0
    done = 0
    pc = time.perf_counter_ns
    t0 = pc()
    end = t0 + int(args.seconds * 1e9)

    async def one(c: Conn, due: int) -> None:
        nonlocal ok, done
        try:
            status = await asyncio.wait_for(c.call(), args.timeout)
        except (OSError, asyncio.IncompleteReadError, asyncio.LimitOverrunError, ValueError) as e:
            errors[type(e).__name__] += 1
            c.close()
        except TimeoutError:
            errors["timeout"] += 1
            c.close()
        else:
            if status == 200:
                ok += 1
            else:
                errors[f"http_{status}"] += 1
        done += 1
        lat.append(pc() - due)

    if args.mode == "closed":

        async def worker(c: Conn) -> None:
            while pc() < end and done < args.max_requests:
                await one(c, pc())

        await asyncio.gather(*(worker(c) for c in conns))
    else:
        free: asyncio.Queue[Conn] = asyncio.Queue()
        for c in conns:
            free.put_nowait(c)
        interval = int(1e9 / args.rate)
        tasks: set[asyncio.Task[None]] = set()
        waited_for_conn = 0

        async def dispatch(due: int) -> None:
            nonlocal waited_for_conn
            if free.empty():
                waited_for_conn += 1
            c = await free.get()
            try:
                await one(c, due)
            finally:
                free.put_nowait(c)

        i = 0
        while True:
            due = t0 + i * interval
            if due >= end or i >= args.max_requests:
                break
            delay = (due - pc()) / 1e9
            if args.spin:  # stay awake: a sleeping generator measures its own wake-ups too
                while pc() < due:  # noqa: ASYNC110 - a deliberate spin
                    await asyncio.sleep(0)
            elif delay > 0:
                await asyncio.sleep(delay)
            t = asyncio.create_task(dispatch(due))
            tasks.add(t)
            t.add_done_callback(tasks.discard)
            i += 1
        if tasks:
            await asyncio.wait(tasks, timeout=args.timeout + 1)
        errors_extra = {"generator_waited_for_a_connection": waited_for_conn}
    elapsed = (pc() - t0) / 1e9
    for c in conns:
        c.close()
    out: dict[str, object] = {
        "mode": args.mode,
        "conns": args.conns,
        "requests": done,
        "ok": ok,
        "errors": dict(errors),
        "error_count": sum(errors.values()),
        "elapsed_s": round(elapsed, 3),
        "rate_per_s": round(done / elapsed, 1) if elapsed else None,
        **_summary(lat),
    }
    if args.mode == "open":
        out["offered_rate_per_s"] = args.rate
        out.update(errors_extra)
    return out


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench._loadgen", description=__doc__)
    ap.add_argument("url")
    ap.add_argument("token")
    ap.add_argument("--mode", choices=["closed", "open"], default="closed")
    ap.add_argument("--conns", type=int, default=16)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rate", type=float, default=500.0)
    ap.add_argument("--timeout", type=float, default=5.0)
    ap.add_argument("--max-requests", type=int, default=1_000_000)
    ap.add_argument("--spin", action="store_true", help="open loop: busy-wait for due times")
    args = ap.parse_args(argv)
    runner = asyncio.run
    with contextlib.suppress(ImportError):
        import uvloop

        runner = uvloop.run
    result = runner(run(args))
    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
