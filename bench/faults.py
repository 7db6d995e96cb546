"""Fault soak: the CI fault tests (``tests/runtime/test_faults_devices.py``) repeated many times on one
real server, to see what one cycle cannot: slow recovery now and then, leaked file descriptors,
growing memory.

A ``satcompass serve --config FILE`` has a serial compass (its device path a symlink to a pty)
and a TCP compass (a device server in this process), and a UDP consumer. Each cycle:

- ``serial``: the symlink removed and the pty closed (unplugged), 0.5 s later a new pty linked
  at the same path (plugged back in);
- ``tcp``: the device server killed (listener and connection reset), 0.5 s later restarted on
  the same port.

Measured per cycle: the time from the device coming back to the first heading from it at the
consumer (recovery), the consumer's longest silence, and after all cycles the server's open file
descriptors (``/proc/PID/fd``) and RSS against the start.

Two attack phases follow, each on a fresh server with a TCP compass (10 Hz) and a UDP output
(10 Hz) to a consumer, and one operator: a keep-alive client polling ``/api/v1/heading`` every
0.1 s, a page load (``/login``, a fresh connection) every second, and an SSE stream. A quiet
window first, then the attack for ``--attack-s`` seconds:

- ``connections``: half-open connections (a request line and nothing more) from
  127.0.0.2-127.0.0.250, as many as ``--conns`` (20,000; capped by this process's descriptor
  limit), kept open: each the server closes is opened again;
- ``logins``: sign-ins with unknown names, each from its own source address in 127.0.0.0/8 (the
  client socket bound to 127.x.y.z), ``--login-clients`` at a time, at most ``--logins``.

Reported per phase: the heading API's p50 / p99 (and failures) and the NMEA output rate, quiet
and under attack; the page loads and SSE events under attack; the server's RSS and descriptors.
Targets: the output rate holds (at least 95 % of the quiet rate) and the heading p50 stays under
50 ms.

Run: ``.venv/bin/python -m bench.faults [--cycles N] [--phases devices,connections,logins]``.
Targets: every cycle recovers (serial within 1 s: the node is checked every 0.25 s; TCP within
the backoff's 2 s), the consumer never silent for 0.5 s, no descriptor leaked.
Writes ``var/bench/faults.json``.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import resource
import selectors
import socket
import sys
import threading
import time
import tty
from collections.abc import Sequence
from typing import Any

import httpx

from bench._common import ROOT, VAR, rss_bytes, satcompass, summary_ms, toml, write_result

sys.path.insert(0, str(ROOT))  # tests.runtime.test_faults_devices: the CI fault test's devices
from tests.runtime.test_faults_devices import Consumer, Devices


def _fds(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/fd"))


def _wait_heading(consumer: Consumer, mark: int, value: float, timeout_s: float) -> float | None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if value in consumer.headings(mark):
            for t, line in consumer.since(mark):
                if line[3:6] == "HDT" and float(line.split(",")[1]) == value:
                    return t
        time.sleep(0.01)
    return None


def _devices(args: argparse.Namespace) -> tuple[dict[str, Any], dict[str, bool]]:
    work = VAR / "faults"
    work.mkdir(parents=True, exist_ok=True)
    link = work / "compass"
    link.unlink(missing_ok=True)
    master, slave = os.openpty()
    tty.setraw(slave)
    link.symlink_to(os.ttyname(slave))
    consumer = Consumer()
    serial_dev = Devices(roles=("compass",))
    serial_dev.kill("compass")
    serial_dev.compass_fd = master
    tcp_dev = Devices(roles=("compass",))
    tcp_port = tcp_dev.ports["compass"]
    sources = [
        {"name": "compass-serial", "role": "compass", "kind": "serial", "device": str(link),
         "baudrate": 38400, "no_data_timeout_s": 2},
        {"name": "compass-tcp", "role": "compass", "kind": "tcp", "host": "127.0.0.1",
         "port": tcp_port, "no_data_timeout_s": 2},
    ]  # fmt: skip
    outputs = [{"name": "radar", "kind": "udp", "host": "127.0.0.1", "port": consumer.port,
                "rate_hz": 10}]  # fmt: skip
    tcp_dev.state.silent.add("compass")  # one compass at a time
    serial_dev.start()
    tcp_dev.start()
    recover: dict[str, list[int]] = {"serial": [], "tcp": []}
    failed: dict[str, int] = {"serial": 0, "tcp": 0}
    gaps: list[float] = []
    result: dict[str, Any] = {}
    try:
        with satcompass(work, toml(sources=sources, outputs=outputs)) as s:
            value = 10.0
            serial_dev.state.compass_deg = value
            if _wait_heading(consumer, 0, value, 10) is None:
                raise RuntimeError("no heading from the serial compass")
            time.sleep(1.0)
            fds0, rss0 = _fds(s.pid), rss_bytes(s.pid)
            for _ in range(args.cycles):
                # serial: unplug, plug back
                mark = consumer.mark()
                serial_dev.compass_fd = None
                link.unlink()
                os.close(master)
                os.close(slave)
                time.sleep(0.5)
                master, slave = os.openpty()
                tty.setraw(slave)
                value += 1.0
                serial_dev.state.compass_deg = value
                t_back = time.monotonic()
                link.symlink_to(os.ttyname(slave))
                serial_dev.compass_fd = master
                t = _wait_heading(consumer, mark, value, 10)
                if t is None:
                    failed["serial"] += 1
                else:
                    recover["serial"].append(int((t - t_back) * 1e9))
                gaps.append(consumer.max_gap_s(mark))
                # tcp: the device server dies and comes back
                serial_dev.state.silent.add("compass")
                tcp_dev.state.silent.discard("compass")
                value += 1.0
                tcp_dev.state.compass_deg = value
                _wait_heading(consumer, mark, value, 10)
                mark = consumer.mark()
                tcp_dev.kill("compass")
                time.sleep(0.5)
                value += 1.0
                tcp_dev.state.compass_deg = value
                t_back = time.monotonic()
                tcp_dev.listen("compass", tcp_port)
                t = _wait_heading(consumer, mark, value, 15)
                if t is None:
                    failed["tcp"] += 1
                else:
                    recover["tcp"].append(int((t - t_back) * 1e9))
                gaps.append(consumer.max_gap_s(mark))
                tcp_dev.state.silent.add("compass")
                serial_dev.state.silent.discard("compass")
            time.sleep(1.0)
            result["fds"] = {"start": fds0, "end": _fds(s.pid)}
            result["rss_mb"] = {
                "start": round(rss0 / 1e6, 1),
                "end": round(rss_bytes(s.pid) / 1e6, 1),
            }
            status = s.get("/api/v1/status", s.token("read"))
            result["engine_errors"] = status["engine_errors"]
            result["connects"] = {n: h["connects"] for n, h in status["sources"].items()}
    finally:
        serial_dev.close()
        tcp_dev.close()
        consumer.close()
        for fd in (master, slave):
            with contextlib.suppress(OSError):
                os.close(fd)
    result["recovery"] = {k: summary_ms(v) for k, v in recover.items()}
    result["failed_cycles"] = failed
    result["max_consumer_gap_s"] = round(max(gaps), 3) if gaps else None
    checks = {
        "all_recovered": sum(failed.values()) == 0,
        "serial_within_1s": (result["recovery"]["serial"]["max_ms"] or 1e9) <= 1000,
        "tcp_within_2s": (result["recovery"]["tcp"]["max_ms"] or 1e9) <= 2000,
        "consumer_never_silent_0.5s": (result["max_consumer_gap_s"] or 1e9) < 0.5,
        "no_fd_leak": result["fds"]["end"] <= result["fds"]["start"],
    }
    for k in ("serial", "tcp"):
        r = result["recovery"][k]
        print(
            f"  {k:<7} recovered {r['n']}/{args.cycles}: p50 {r['p50_ms']} ms, max {r['max_ms']} ms"
        )
    print(f"  consumer's longest silence {result['max_consumer_gap_s']} s; fds {result['fds']}; "
          f"RSS {result['rss_mb']} MB; connects {result['connects']}")  # fmt: skip
    return result, checks


# --------------------------------------------------------------------------------------------
# attacks


class _Operator:
    """One operator during an attack: the heading polled on a kept-alive connection every 0.1 s,
    a page load on a fresh connection every second, and an SSE stream (its events counted)."""

    def __init__(self, base: str, token: str) -> None:
        self.base, self.token = base, token
        self.heading: list[int] = []
        self.heading_failed = 0
        self.pages: list[int] = []
        self.pages_failed = 0
        self.events = 0
        self.recording = False
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=f, daemon=True)
                         for f in (self._poll, self._page, self._stream)]  # fmt: skip

    def start(self) -> _Operator:
        for t in self._threads:
            t.start()
        return self

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=15)

    def reset(self) -> None:
        self.heading, self.pages = [], []
        self.heading_failed = self.pages_failed = self.events = 0

    def _poll(self) -> None:
        auth = {"authorization": f"Bearer {self.token}"}
        with httpx.Client(base_url=self.base, timeout=10) as c:
            while not self._stop.is_set():
                t0 = time.perf_counter_ns()
                try:
                    ok = c.get("/api/v1/heading", headers=auth).status_code == 200
                except httpx.HTTPError:
                    ok = False
                if ok:
                    self.heading.append(time.perf_counter_ns() - t0)
                else:
                    self.heading_failed += 1
                self._stop.wait(0.1)

    def _page(self) -> None:
        while not self._stop.is_set():
            t0 = time.perf_counter_ns()
            try:
                ok = httpx.get(self.base + "/login", timeout=10).status_code == 200
            except httpx.HTTPError:
                ok = False
            if ok:
                self.pages.append(time.perf_counter_ns() - t0)
            else:
                self.pages_failed += 1
            self._stop.wait(1.0)

    def _stream(self) -> None:
        auth = {"authorization": f"Bearer {self.token}"}
        while not self._stop.is_set():
            with (
                contextlib.suppress(httpx.HTTPError),
                httpx.stream(
                    "GET", self.base + "/api/v1/stream", headers=auth,
                    timeout=httpx.Timeout(10, read=30),
                ) as r,
            ):  # fmt: skip
                for line in r.iter_lines():
                    if line.startswith("event:"):
                        self.events += 1
                    if self._stop.is_set():
                        return
            self._stop.wait(0.5)


def _half_open(base: str, want: int, stop: threading.Event, stats: dict[str, int]) -> None:
    """Keep ``want`` half-open connections to the server, from 127.0.0.2-127.0.0.250."""
    host, port = base.removeprefix("http://").split(":")
    addr = (host, int(port))
    sel = selectors.DefaultSelector()
    n = 0
    while not stop.is_set():
        while len(sel.get_map()) < want and not stop.is_set():
            s = socket.socket()
            s.settimeout(2.0)
            try:
                s.bind((f"127.0.0.{2 + n % 249}", 0))
                s.connect(addr)
                s.sendall(b"GET /api/v1/heading HTTP/1.1\r\n")
            except OSError:
                s.close()
                stats["connect_failed"] += 1
                stop.wait(0.01)
                break
            n += 1
            stats["opened"] += 1
            s.setblocking(False)
            sel.register(s, selectors.EVENT_READ)
            stats["max_open"] = max(stats["max_open"], len(sel.get_map()))
        for key, _ in sel.select(timeout=0.05):  # the server closed (EOF, reset, a reply)
            sel.unregister(key.fileobj)
            key.fileobj.close()  # type: ignore[union-attr]
            stats["closed_by_server"] += 1
    for key in list(sel.get_map().values()):
        key.fileobj.close()  # type: ignore[union-attr]
    sel.close()


def _logins(base: str, stop: threading.Event, stats: dict[str, int], budget: list[int]) -> None:
    """Sign-ins with unknown names, each from a new source address in 127.0.0.0/8."""
    host, port = base.removeprefix("http://").split(":")
    addr = (host, int(port))
    while not stop.is_set():
        with _LOCK:
            if budget[0] <= 0:
                return
            budget[0] -= 1
            i = stats["sent"]
            stats["sent"] += 1
        src = f"127.{1 + (i // 65025) % 254}.{1 + (i // 255) % 255}.{1 + i % 255}"
        body = f"name=nobody-{i}&password=guess-{i}-xxxxxxxx&next=%2F".encode()
        req = (
            f"POST /login HTTP/1.1\r\nhost: {host}:{port}\r\norigin: {base}\r\n"
            "content-type: application/x-www-form-urlencoded\r\nconnection: close\r\n"
            f"content-length: {len(body)}\r\n\r\n"
        ).encode() + body
        try:
            with socket.socket() as s:
                s.settimeout(30)
                s.bind((src, 0))
                s.connect(addr)
                s.sendall(req)
                head = s.recv(64)
            code = head[9:12].decode(errors="replace") or "eof"
        except OSError:
            code = "error"
        with _LOCK:
            stats[code] = stats.get(code, 0) + 1


_LOCK = threading.Lock()


def _rate(consumer: Consumer, t0: float, t1: float) -> float:
    n = sum(1 for t, line in consumer.got if t0 <= t < t1 and line[3:6] == "HDT")
    return n / (t1 - t0)


def _attack(kind: str, args: argparse.Namespace) -> tuple[dict[str, Any], dict[str, bool]]:
    work = VAR / f"faults-{kind}"
    consumer = Consumer()
    dev = Devices(roles=("compass",)).start()
    sources = [{"name": "compass", "role": "compass", "kind": "tcp", "host": "127.0.0.1",
                "port": dev.ports["compass"], "no_data_timeout_s": 2}]  # fmt: skip
    outputs = [{"name": "radar", "kind": "udp", "host": "127.0.0.1", "port": consumer.port,
                "rate_hz": 10}]  # fmt: skip
    result: dict[str, Any] = {}
    try:
        with satcompass(work, toml(sources=sources, outputs=outputs), start_s=120) as s:
            if _wait_heading(consumer, 0, dev.state.compass_deg, 30) is None:
                raise RuntimeError("no heading at the consumer")
            op = _Operator(s.base, s.token("read")).start()
            try:
                time.sleep(args.quiet_s)
                op.reset()
                t0 = time.monotonic()
                time.sleep(args.quiet_s)
                t1 = time.monotonic()
                quiet = {"heading": summary_ms(op.heading), "rate_hz": round(_rate(consumer, t0, t1), 2),
                         "rss_mb": round(rss_bytes(s.pid) / 1e6, 1), "fds": _fds(s.pid)}  # fmt: skip
                op.reset()
                stop = threading.Event()
                stats: dict[str, int] = {"opened": 0, "closed_by_server": 0, "connect_failed": 0,
                                         "max_open": 0, "sent": 0}  # fmt: skip
                if kind == "connections":
                    threads = [threading.Thread(target=_half_open,
                                                args=(s.base, args.conns, stop, stats), daemon=True)]  # fmt: skip
                else:
                    budget = [args.logins]
                    threads = [threading.Thread(target=_logins, args=(s.base, stop, stats, budget),
                                                daemon=True) for _ in range(args.login_clients)]  # fmt: skip
                rss_max, fds_max = 0, 0
                t0 = time.monotonic()
                for t in threads:
                    t.start()
                while time.monotonic() - t0 < args.attack_s:
                    time.sleep(0.5)
                    rss_max = max(rss_max, rss_bytes(s.pid))
                    fds_max = max(fds_max, _fds(s.pid))
                t1 = time.monotonic()
                attacked = {
                    "heading": summary_ms(op.heading),
                    "heading_failed": op.heading_failed,
                    "pages": summary_ms(op.pages),
                    "pages_failed": op.pages_failed,
                    "sse_events": op.events,
                    "rate_hz": round(_rate(consumer, t0, t1), 2),
                    "rss_mb_max": round(rss_max / 1e6, 1),
                    "fds_max": fds_max,
                    "attacker": dict(stats),
                }
                stop.set()
                for t in threads:
                    t.join(timeout=60)
                attacked["rss_mb_after"] = round(rss_bytes(s.pid) / 1e6, 1)
            finally:
                op.close()
            result = {"quiet": quiet, "attack": attacked, "attack_s": args.attack_s}
    finally:
        dev.close()
        consumer.close()
    p50 = result["attack"]["heading"]["p50_ms"]
    checks = {
        f"{kind}_output_rate_holds": result["attack"]["rate_hz"]
        >= 0.95 * result["quiet"]["rate_hz"],
        f"{kind}_heading_p50_under_50ms": p50 is not None and p50 < 50,
    }
    q, a = result["quiet"], result["attack"]
    print(f"  {kind}: heading p50/p99 {q['heading']['p50_ms']}/{q['heading']['p99_ms']} ms quiet, "
          f"{a['heading']['p50_ms']}/{a['heading']['p99_ms']} ms attacked "
          f"({a['heading']['n']} ok, {a['heading_failed']} failed); NMEA {q['rate_hz']} -> "
          f"{a['rate_hz']} Hz; pages {a['pages']['n']} ok {a['pages_failed']} failed "
          f"(p50 {a['pages']['p50_ms']} ms); SSE events {a['sse_events']}; RSS {q['rss_mb']} -> "
          f"{a['rss_mb_max']} MB; fds {q['fds']} -> {a['fds_max']}; attacker {a['attacker']}")  # fmt: skip
    return result, checks


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.faults", description=__doc__)
    ap.add_argument("--cycles", type=int, default=10)
    ap.add_argument("--phases", default="devices,connections,logins")
    ap.add_argument("--conns", type=int, default=20_000)
    ap.add_argument("--logins", type=int, default=20_000)
    ap.add_argument("--login-clients", type=int, default=32)
    ap.add_argument("--attack-s", type=float, default=20.0)
    ap.add_argument("--quiet-s", type=float, default=3.0)
    args = ap.parse_args(argv)
    phases = [p for p in args.phases.split(",") if p]
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    with contextlib.suppress(ValueError, OSError):
        resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
        soft = hard
    args.conns = min(args.conns, soft - 500)  # this process's own descriptors
    result: dict[str, Any] = {"args": vars(args)}
    checks: dict[str, bool] = {}
    for phase in phases:
        print(f"{phase}:")
        r, c = _devices(args) if phase == "devices" else _attack(phase, args)
        result[phase] = r
        checks.update(c)
    result["checks"] = checks
    write_result("faults", result, "python -m bench.faults " + " ".join(argv or []))
    for k, ok in checks.items():
        print(f"{k}: {'met' if ok else 'MISSED'}")
    return 0 if all(checks.values()) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
