"""A recorded stream served over TCP, for the benchmarks, in its own process:

    python -m bench._feeder LOG

Listens on 127.0.0.1, one port per channel of the log (``compass``, ``gps``, ``acu``), and
prints ``ports compass=P gps=P acu=P``. Every client connected to a channel's port gets that
channel's sentences (so satcompass and a peer fed at once get the very same bytes). Commands,
one per line on standard input:

- ``wait N``: until every channel has N clients; prints ``connected``;
- ``play SPEED SECONDS``: play the log on from where it stopped, at SPEED times its own timing
  (looping at its end), for SECONDS; prints one JSON line ``{"sent": {channel: n}, ...}``;
- ``quit``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import sys
import time

from app.nmea.logfile import LogRecord, iter_log

CHANNELS = ("compass", "gps", "acu")


class Feeder:
    def __init__(self, path: str) -> None:
        with open(path) as f:
            self.records = [
                (r.t, r.channel, (r.sentence + "\r\n").encode())
                for r in iter_log(f)
                if isinstance(r, LogRecord)
            ]
        if not self.records:
            raise SystemExit(f"{path}: no records")
        self.span = self.records[-1][0] - self.records[0][0] + 0.1
        self.pos = 0
        self.lap = 0
        self.clients: dict[str, list[asyncio.StreamWriter]] = {c: [] for c in CHANNELS}
        self.servers: list[asyncio.Server] = []
        self.overflow = 0

    async def listen(self) -> dict[str, int]:
        ports = {}
        for ch in CHANNELS:

            async def on_client(
                r: asyncio.StreamReader, w: asyncio.StreamWriter, ch: str = ch
            ) -> None:
                self.clients[ch].append(w)
                with contextlib.suppress(OSError):
                    while await r.read(4096):  # a peer may write (headings back): ignore
                        pass
                with contextlib.suppress(ValueError):
                    self.clients[ch].remove(w)

            s = await asyncio.start_server(on_client, "127.0.0.1", 0)
            self.servers.append(s)
            ports[ch] = s.sockets[0].getsockname()[1]
        return ports

    def _t(self, i: int) -> float:
        return self.records[i][0] + self.lap * self.span

    async def play(self, speed: float, seconds: float) -> dict[str, object]:
        sent = dict.fromkeys(CHANNELS, 0)
        t0 = time.monotonic()
        log0 = self._t(self.pos)
        end = t0 + seconds
        while True:
            now = time.monotonic()
            if now >= end:
                break
            due_log = log0 + (now - t0) * speed
            batch: dict[str, list[bytes]] = {c: [] for c in CHANNELS}
            while self._t(self.pos) <= due_log:
                _, ch, line = self.records[self.pos]
                batch[ch].append(line)
                sent[ch] += 1
                self.pos += 1
                if self.pos == len(self.records):
                    self.pos = 0
                    self.lap += 1
            for ch, lines in batch.items():
                if lines:
                    data = b"".join(lines)
                    for w in self.clients[ch]:
                        if w.transport.get_write_buffer_size() > 4_000_000:
                            self.overflow += 1
                            continue
                        w.write(data)
            next_log = self._t(self.pos)
            wait = (next_log - log0) / speed - (time.monotonic() - t0)
            await asyncio.sleep(min(max(wait, 0.001), max(0.0, end - time.monotonic())))
        elapsed = time.monotonic() - t0
        total = sum(sent.values())
        return {
            "sent": sent,
            "total": total,
            "elapsed_s": round(elapsed, 3),
            "rate_per_s": round(total / elapsed, 1),
            "overflow": self.overflow,
        }


async def main_async(path: str) -> None:
    feeder = Feeder(path)
    ports = await feeder.listen()
    print("ports " + " ".join(f"{c}={p}" for c, p in ports.items()), flush=True)
    loop = asyncio.get_running_loop()
    while True:
        line = await loop.run_in_executor(None, sys.stdin.readline)
        words = line.split()
        if not words or words[0] == "quit":
            break
        if words[0] == "wait":
            n = int(words[1])
            deadline = time.monotonic() + 60
            while any(len(v) < n for v in feeder.clients.values()):
                if time.monotonic() > deadline:
                    break
                await asyncio.sleep(0.05)
            counts = {c: len(v) for c, v in feeder.clients.items()}
            print(f"connected {json.dumps(counts)}", flush=True)
        elif words[0] == "play":
            result = await feeder.play(float(words[1]), float(words[2]))
            print(json.dumps(result), flush=True)
    for s in feeder.servers:
        s.close()
    for ws in feeder.clients.values():
        for w in ws:
            w.close()


def main(argv: list[str]) -> int:
    runner = asyncio.run
    with contextlib.suppress(ImportError):
        import uvloop

        runner = uvloop.run
    runner(main_async(argv[0]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
