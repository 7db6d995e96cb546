"""Fault soak: the CI fault tests (``tests/test_faults_devices.py``) repeated many times on one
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

Run: ``.venv/bin/python -m bench.faults [--cycles N]``. Targets: every cycle recovers (serial
within 1 s: the node is checked every 0.25 s; TCP within the backoff's 2 s), the consumer never
silent for 0.5 s, no descriptor leaked. Writes ``var/bench/faults.json``.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
import tty
from collections.abc import Sequence
from typing import Any

from bench._common import ROOT, VAR, rss_bytes, satcompass, summary_ms, toml, write_result

sys.path.insert(0, str(ROOT / "tests"))
from test_faults_devices import Consumer, Devices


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


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.faults", description=__doc__)
    ap.add_argument("--cycles", type=int, default=10)
    args = ap.parse_args(argv)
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
    result: dict[str, Any] = {"args": vars(args)}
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
    result["checks"] = checks
    write_result("faults", result, "python -m bench.faults " + " ".join(argv or []))
    for k in ("serial", "tcp"):
        r = result["recovery"][k]
        print(
            f"  {k:<7} recovered {r['n']}/{args.cycles}: p50 {r['p50_ms']} ms, max {r['max_ms']} ms"
        )
    print(f"  consumer's longest silence {result['max_consumer_gap_s']} s; fds {result['fds']}; "
          f"RSS {result['rss_mb']} MB; connects {result['connects']}")  # fmt: skip
    for k, ok in checks.items():
        print(f"{k}: {'met' if ok else 'MISSED'}")
    return 0 if all(checks.values()) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
