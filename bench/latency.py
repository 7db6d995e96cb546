"""Latency: a compass ``$HCHDT`` written to a source -> the corrected ``HDT`` leaving a UDP output.

A real ``satcompass serve --config FILE`` runs with two compass sources, a pty read as a serial
port and a TCP connection to this process, and UDP outputs to 127.0.0.1. This process writes
``$HCHDT`` sentences, each with its own heading value (a slow turn in 0.01° steps), paced by the
clock, and receives the output datagrams in the same thread (``select``): each output is matched
to its input by the heading value, and the time between writing the input and receiving its
output is one latency sample (``time.perf_counter_ns``, one clock for both ends).

Cells, one after the other, each ``--count`` sentences:

- ``pty`` and ``tcp``, with 0 and then with ``--sse`` (50) live-stream clients reading
  ``/api/v1/stream`` with a read token, from a separate process (``bench._sse``);
- ``gpsd``: the same sentences written to a pty read by a real gpsd (``gpsd -N -n -b -S PORT``),
  matched to the ``heading`` of its ``ATT`` reports on its JSON socket (``?WATCH``): the peer;
- ``nominal``: the shelter's case, a 10 Hz compass into an output at its default ``rate_hz =
  10`` (fewer samples: it takes 100 ms each).

Pacing: the output's rate limit (``rate_hz`` <= 50) is part of the path. An output sends a new
heading at once when at least 0.9 of its period has passed since the last new one (else it is
held until the output's timer finds its turn, and a newer one replaces it), and repeats the latest only after 1.5
periods without a new one. The main cells use an output at 50 Hz (18 ms) and inputs every 22 ms,
so every heading is sent as it comes unless the machine delays one by more than 4 ms relative
to the one before: what is measured is the path, not the rate limiter and not queueing. The
``nominal`` cell shows the shelter's defaults end to end.

Run: ``.venv/bin/python -m bench.latency [--count N] [--interval-ms MS] [--sse N]``
(``make bench`` runs the defaults: 2,000 per cell; the documented figures use ``--count 10000``).
Target: p99 <= 2 ms (aim: gpsd's own p99). Writes ``var/bench/latency.json``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import select
import shutil
import socket
import subprocess
import sys
import time
import tty
from collections.abc import Callable, Sequence
from typing import Any

from app.nmea.build import hdt
from bench._common import (
    VAR,
    free_port,
    helper,
    satcompass,
    scheduling_noise,
    summary_ms,
    toml,
    write_result,
)

TARGET_P99_MS = 2.0
GPSD = shutil.which("gpsd") or ("/usr/sbin/gpsd" if os.path.exists("/usr/sbin/gpsd") else None)
_HDT = re.compile(rb"\$..HDT,([0-9.]+),T\*")


def _pty() -> tuple[int, int, str]:
    master, slave = os.openpty()
    tty.setraw(slave)
    os.set_blocking(master, False)
    return master, slave, os.ttyname(slave)


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        try:
            n = os.write(fd, view)
        except BlockingIOError:
            select.select([], [fd], [], 0.1)
            continue
        view = view[n:]


class Cell:
    """One measured run: write ``count`` sentences at ``interval_ns`` with ``write``; every
    readable ``inputs`` socket/fd is read with its ``decode`` giving heading keys."""

    def __init__(
        self,
        name: str,
        write: Callable[[bytes], None],
        inputs: dict[Any, Callable[[bytes], list[str]]],
        drains: Sequence[int] = (),
    ) -> None:
        self.name = name
        self.write = write
        self.inputs = inputs
        self.drains = list(drains)  # fds read and ignored (a pty master's echo or probes)

    def run(self, count: int, interval_ns: int, base_deg: float) -> dict[str, Any]:
        fds: dict[int, Any] = {}
        for obj in self.inputs:
            fds[obj if isinstance(obj, int) else obj.fileno()] = obj
        watch = list(fds) + self.drains
        buffers: dict[int, bytes] = dict.fromkeys(fds, b"")
        pending: dict[str, int] = {}
        samples: list[int] = []
        unmatched = 0
        i = 0
        pc = time.perf_counter_ns
        next_t = pc() + interval_ns
        end_by: int | None = None
        while True:
            now = pc()
            if i < count and now >= next_t:
                h = (base_deg + i * 0.01) % 360.0
                line = (hdt(h, "HC") + "\r\n").encode()
                pending[f"{h:.2f}"] = pc()
                self.write(line)
                i += 1
                next_t += interval_ns
                if next_t < now:  # we fell behind (a stall here): do not burst to catch up
                    next_t = now + interval_ns
                continue
            if i >= count:
                if end_by is None:
                    end_by = now + 1_000_000_000  # wait up to 1 s for the last outputs
                if not pending or now >= end_by:
                    break
                timeout = 0.05
            else:
                timeout = max(0.0, (next_t - now) / 1e9)
            readable, _, _ = select.select(watch, [], [], timeout)
            t = pc()
            for fd in readable:
                if fd in self.drains:
                    with contextlib.suppress(BlockingIOError, OSError):
                        os.read(fd, 65536)
                    continue
                obj = fds[fd]
                try:
                    data = obj.recv(65536) if not isinstance(obj, int) else os.read(obj, 65536)
                except (BlockingIOError, InterruptedError):
                    continue
                data = buffers[fd] + data
                keys, buffers[fd] = self._decode(obj, data)
                for key in keys:
                    sent = pending.pop(key, None)
                    if sent is None:
                        unmatched += 1
                    else:
                        samples.append(t - sent)
        out = summary_ms(samples)
        out.update(
            {
                "sent": count,
                "matched": len(samples),
                "lost": len(pending),
                "unmatched_outputs": unmatched,
                "interval_ms": interval_ns / 1e6,
            }
        )
        return out

    def _decode(self, obj: Any, data: bytes) -> tuple[list[str], bytes]:
        decode = self.inputs[obj]
        if isinstance(obj, socket.socket) and obj.type == socket.SOCK_DGRAM:
            return decode(data), b""
        # a byte stream: only complete lines
        cut = data.rfind(b"\n")
        if cut < 0:
            return [], data
        return decode(data[: cut + 1]), data[cut + 1 :]


def hdt_keys(data: bytes) -> list[str]:
    return [f"{float(m.group(1)):.2f}" for m in _HDT.finditer(data)]


def att_keys(data: bytes) -> list[str]:
    keys = []
    for line in data.splitlines():
        if b'"ATT"' not in line:
            continue
        try:
            obj = json.loads(line)
        except ValueError:
            continue
        h = obj.get("heading")
        if isinstance(h, int | float):
            keys.append(f"{float(h):.2f}")
    return keys


def _drain_socket(sock: socket.socket, quiet_s: float = 0.05) -> None:
    while select.select([sock], [], [], quiet_s)[0]:
        with contextlib.suppress(BlockingIOError):
            sock.recv(65536)


def _metrics_latency(base: str) -> dict[str, float]:
    import httpx

    text = httpx.get(base + "/api/v1/metrics", timeout=10).text
    out = {}
    for m in re.finditer(
        r'satcompass_engine_latency_seconds\{quantile="([0-9.]+)"\} ([0-9.e+-]+)', text
    ):
        out[f"p{round(float(m.group(1)) * 100)}_ms"] = round(float(m.group(2)) * 1e3, 4)
    return out


def run_gpsd(count: int, interval_ns: int, warmup: int) -> dict[str, Any]:
    if GPSD is None:
        return {"skipped": "gpsd is not installed (Debian package gpsd)"}
    master, slave, path = _pty()
    port = free_port()
    proc = subprocess.Popen(
        [GPSD, "-N", "-n", "-b", "-S", str(port), path],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    sock: socket.socket | None = None
    try:
        deadline = time.monotonic() + 5
        while True:
            try:
                sock = socket.create_connection(("127.0.0.1", port), timeout=1)
                break
            except OSError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    return {"skipped": "gpsd did not start"}
                time.sleep(0.05)
        sock.sendall(b'?WATCH={"enable":true,"json":true}\n')
        sock.setblocking(False)
        cell = Cell("gpsd", lambda b: _write_all(master, b), {sock: att_keys}, drains=[master])
        # warm-up: until gpsd has recognised the NMEA stream and reports ATT
        t0 = time.monotonic()
        warm = {"matched": 0}
        while warm["matched"] < warmup // 2 and time.monotonic() - t0 < 15:
            warm = cell.run(warmup, interval_ns, 300.0)
        result = cell.run(count, interval_ns, 200.0)
        result["gpsd_version"] = _gpsd_version(GPSD)
        return result
    finally:
        if sock is not None:
            sock.close()
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
        for fd in (master, slave):
            with contextlib.suppress(OSError):
                os.close(fd)


def _gpsd_version(exe: str) -> str:
    r = subprocess.run([exe, "-V"], capture_output=True, text=True, timeout=10)
    return (r.stdout or r.stderr).strip().splitlines()[0] if (r.stdout or r.stderr) else "?"


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.latency", description=__doc__)
    ap.add_argument("--count", type=int, default=2000, help="sentences per cell")
    ap.add_argument("--interval-ms", type=float, default=22.0, help="pace of the inputs")
    ap.add_argument("--sse", type=int, default=50, help="live-stream clients in the SSE cells")
    ap.add_argument("--nominal-count", type=int, default=300, help="sentences, 10 Hz cell")
    ap.add_argument("--warmup", type=int, default=200, help="unmeasured sentences per source")
    args = ap.parse_args(argv)
    interval_ns = int(args.interval_ms * 1e6)
    work = VAR / "latency"

    master, slave, pty_path = _pty()
    listener = socket.create_server(("127.0.0.1", 0))
    tcp_port = listener.getsockname()[1]
    udp_fast = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp_fast.bind(("127.0.0.1", 0))
    udp_fast.setblocking(False)
    udp_nominal = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp_nominal.bind(("127.0.0.1", 0))
    udp_nominal.setblocking(False)
    config = toml(
        sources=[
            {"name": "compass-pty", "role": "compass", "kind": "serial", "device": pty_path,
             "baudrate": 38400, "no_data_timeout_s": 0},
            {"name": "compass-tcp", "role": "compass", "kind": "tcp", "host": "127.0.0.1",
             "port": tcp_port, "no_data_timeout_s": 0},
        ],
        outputs=[
            {"name": "fast", "kind": "udp", "host": "127.0.0.1",
             "port": udp_fast.getsockname()[1], "rate_hz": 50, "sentences": ["HDT"]},
            {"name": "nominal", "kind": "udp", "host": "127.0.0.1",
             "port": udp_nominal.getsockname()[1], "rate_hz": 10, "sentences": ["HDT"]},
        ],
    )  # fmt: skip
    cells: dict[str, Any] = {}
    extra: dict[str, Any] = {"scheduling_noise": scheduling_noise()}
    t_start = time.perf_counter()
    with satcompass(work, config) as server:
        listener.settimeout(15)
        conn, _ = listener.accept()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.setblocking(False)

        def tcp_write(b: bytes) -> None:
            conn.sendall(b)

        drains = [master, udp_nominal.fileno()]
        pty_cell = Cell("pty", lambda b: _write_all(master, b), {udp_fast: hdt_keys}, drains)
        tcp_cell = Cell("tcp", tcp_write, {udp_fast: hdt_keys}, drains)
        for c in (pty_cell, tcp_cell):  # warm-up (first connection, imports, caches)
            c.run(args.warmup, interval_ns, 300.0)
        _drain_socket(udp_fast)
        base = 0.0
        for n_sse in (0, args.sse):
            sse = None
            if n_sse:
                sse = helper("_sse", server.base, server.token("read"), str(n_sse))
                assert sse.stdout is not None
                ready = sse.stdout.readline().split()
                extra["sse_connected"] = int(ready[1]) if len(ready) == 2 else 0
            for c in (pty_cell, tcp_cell):
                _drain_socket(udp_fast)
                base = (base + 47.0) % 360.0
                key = f"{c.name}_sse{n_sse}"
                cells[key] = c.run(args.count, interval_ns, base)
                print(f"  {key:<12} {_fmt(cells[key])}", flush=True)
            if sse is not None:
                assert sse.stdin is not None and sse.stdout is not None
                sse.stdin.close()
                extra["sse_clients"] = json.loads(sse.stdout.readline() or "{}")
                sse.wait(30)
        nominal = Cell("nominal", tcp_write, {udp_nominal: hdt_keys}, [master, udp_fast.fileno()])
        _drain_socket(udp_nominal)
        cells["tcp_nominal_10hz"] = nominal.run(args.nominal_count, 100_000_000, 5.0)
        print(f"  {'nominal':<12} {_fmt(cells['tcp_nominal_10hz'])} (10 Hz into rate_hz 10)")
        extra["server_metrics_engine_latency"] = _metrics_latency(server.base)
        conn.close()
    listener.close()
    for fd in (master, slave):
        with contextlib.suppress(OSError):
            os.close(fd)
    cells["gpsd"] = run_gpsd(args.count, interval_ns, args.warmup)
    print(f"  {'gpsd':<12} {_fmt(cells['gpsd'])}", flush=True)

    gpsd_p99 = cells["gpsd"].get("p99_ms")
    verdicts = {}
    for key in ("pty_sse0", "tcp_sse0", f"pty_sse{args.sse}", f"tcp_sse{args.sse}"):
        c = cells[key]
        met = c["p99_ms"] is not None and c["p99_ms"] <= TARGET_P99_MS and c["lost"] == 0
        verdicts[key] = {
            "target_p99_ms": TARGET_P99_MS,
            "met": met,
            "vs_gpsd_p99": round(c["p99_ms"] / gpsd_p99, 2) if gpsd_p99 and c["p99_ms"] else None,
        }
    elapsed = time.perf_counter() - t_start
    write_result(
        "latency",
        {"args": vars(args), "cells": cells, "verdicts": verdicts, "elapsed_s": round(elapsed, 1),
         **extra},
        "python -m bench.latency " + " ".join(argv or []),
    )  # fmt: skip
    for key, v in verdicts.items():
        print(f"{key}: p99 {cells[key]['p99_ms']} ms, target <= {TARGET_P99_MS} ms: "
              f"{'met' if v['met'] else 'MISSED'}")  # fmt: skip
    # figures that miss are reported; the exit status says whether something is broken
    broken = [k for k, c in cells.items() if "matched" in c and c["matched"] < 0.95 * c["sent"]]
    if broken:
        print(f"BROKEN: fewer than 95 % of the headings came out in {', '.join(broken)}")
    return 1 if broken else 0


def _fmt(c: dict[str, Any]) -> str:
    if "skipped" in c:
        return f"skipped: {c['skipped']}"
    return (
        f"n={c['matched']}/{c['sent']} p50 {c['p50_ms']} ms  p90 {c['p90_ms']} ms  "
        f"p99 {c['p99_ms']} ms  "
        f"max {c['max_ms']} ms  lost {c['lost']}"
    )


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
