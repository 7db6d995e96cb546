"""API under load: ``GET /api/v1/heading`` while 50 live-stream clients read ``/api/v1/stream``
and the devices keep talking.

A real ``satcompass serve --config FILE`` gets a recorded day of the ``day`` scenario from a TCP
feeder process (``bench._feeder``: compass, GPS and ACU each on its own port, at their nominal
rates, 13 sentences/s), 50 SSE clients from another process (``bench._sse``), and the
HTTP load from a third (``bench._loadgen``: raw keep-alive HTTP/1.1 with a read token):

1. ``peak``: closed loop, 16 connections, 10 s: the highest rate it answers (also once without
   the SSE clients, for comparison);
2. ``500/s``: open loop, requests due at 500 per second for 20 s over up to 32 connections,
   latency counted from when each was due (no coordinated omission).

Before that, the same load against a trivial HTTP server (``bench._rawhttp``) gives the floor:
what the generator, the loopback and this machine's scheduling cost by themselves, and how late
this machine wakes a sleeping thread (``scheduling_noise``).

Then the books are checked: every sentence the feeder sent was accepted by its source, and the
engine counted every one (``/api/v1/status``: sources' ``accepted`` vs the engine's
``counts.sentences``): nothing dropped on the way.

Run: ``.venv/bin/python -m bench.api_load [--sse N] [--rate R] [--seconds S]``.
Targets: peak >= 2,000 req/s, p99 <= 20 ms at 500 req/s, zero errors, no sentence dropped.
Writes ``var/bench/api_load.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bench._common import VAR, helper, satcompass, scheduling_noise, toml, write_result

TARGET_PEAK = 2000.0
TARGET_P99_MS = 20.0


def make_log(path: Path, seconds: float = 900.0) -> Path:
    """A recorded stretch of the ``day`` scenario (deterministic: seed 0)."""
    from app.sim.command import write_log
    from app.sim.simulator import Simulator

    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w") as f:
            write_log(Simulator("day", seed=0), seconds, f, None)
    return path


def _loadgen(base: str, token: str, *args: str, path: str = "/api/v1/heading") -> dict[str, Any]:
    p = helper("_loadgen", base + path, token, *args)
    out, _ = p.communicate(timeout=120)
    return dict(json.loads(out.strip().splitlines()[-1]))


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.api_load", description=__doc__)
    ap.add_argument("--sse", type=int, default=50)
    ap.add_argument("--rate", type=float, default=500.0)
    ap.add_argument("--seconds", type=float, default=20.0, help="open-loop duration")
    ap.add_argument("--peak-seconds", type=float, default=10.0)
    ap.add_argument("--peak-conns", type=int, default=16)
    ap.add_argument("--feed-speed", type=float, default=1.0, help="x nominal device rates")
    args = ap.parse_args(argv)
    work = VAR / "api_load"
    log = make_log(VAR / "day-900s.log")
    feeder = helper("_feeder", str(log))
    assert feeder.stdin is not None and feeder.stdout is not None
    ports = dict(kv.split("=") for kv in feeder.stdout.readline().split()[1:])
    sources = [
        {"name": f"{role}-tcp", "role": role, "kind": "tcp", "host": "127.0.0.1",
         "port": int(ports[role])}
        for role in ("compass", "gps", "acu")
    ]  # fmt: skip
    outputs = [{"name": "radar", "kind": "udp", "host": "127.0.0.1", "port": 9, "rate_hz": 10}]
    results: dict[str, Any] = {"args": vars(args), "scheduling_noise": scheduling_noise()}
    results["floor"] = floor(args)
    print(f"  floor (trivial server), peak: {_fmt(results['floor']['peak'])}", flush=True)
    print(
        f"  floor (trivial server), {args.rate:g}/s: {_fmt(results['floor']['open'])}", flush=True
    )
    try:
        with satcompass(work, toml(sources=sources, outputs=outputs)) as s:
            feeder.stdin.write("wait 1\n")
            feeder.stdin.flush()
            results["feeder_clients"] = feeder.stdout.readline().strip()
            token = s.token("read")
            total_s = 3 + 2 * args.peak_seconds + args.seconds + 15
            feeder.stdin.write(f"play {args.feed_speed} {total_s}\n")
            feeder.stdin.flush()
            t_feed = time.monotonic()
            _loadgen(s.base, token, "--mode", "closed", "--conns", "4", "--seconds", "2")  # warm
            results["peak_without_sse"] = _loadgen(
                s.base, token, "--mode", "closed", "--conns", str(args.peak_conns),
                "--seconds", str(args.peak_seconds),
            )  # fmt: skip
            print(f"  peak, no SSE clients:  {_fmt(results['peak_without_sse'])}", flush=True)
            sse = helper("_sse", s.base, token, str(args.sse))
            assert sse.stdout is not None and sse.stdin is not None
            results["sse_connected"] = int(sse.stdout.readline().split()[1])
            results["peak"] = _loadgen(
                s.base, token, "--mode", "closed", "--conns", str(args.peak_conns),
                "--seconds", str(args.peak_seconds),
            )  # fmt: skip
            print(f"  peak, {args.sse} SSE clients: {_fmt(results['peak'])}", flush=True)
            results["open"] = _loadgen(
                s.base, token, "--mode", "open", "--rate", str(args.rate), "--conns", "32",
                "--seconds", str(args.seconds),
            )  # fmt: skip
            print(f"  {args.rate:g}/s offered:     {_fmt(results['open'])}", flush=True)
            sse.stdin.close()
            results["sse"] = json.loads(sse.stdout.readline() or "{}")
            sse.wait(30)
            # the feeder plays on to its end; then the books
            feed = json.loads(feeder.stdout.readline())
            results["feed"] = feed
            results["feed_wall_s"] = round(time.monotonic() - t_feed, 1)
            time.sleep(1.0)
            status = s.get("/api/v1/status", token)
            accepted = {n: h["accepted"] for n, h in status["sources"].items()}
            rejected = {n: h["rejected_total"] for n, h in status["sources"].items()}
            results["books"] = {
                "fed": feed["total"],
                "sources_accepted": accepted,
                "sources_rejected": rejected,
                "engine_sentences": status["counts"]["sentences"],
                "engine_errors": status["engine_errors"],
                "stream_dropped_clients": _metric(
                    s.base, "satcompass_stream_dropped_clients_total"
                ),
            }
    finally:
        if feeder.poll() is None:
            feeder.stdin.write("quit\n")
            feeder.stdin.flush()
            try:
                feeder.wait(10)
            except Exception:
                feeder.kill()
    b = results["books"]
    total_accepted = sum(b["sources_accepted"].values()) + sum(b["sources_rejected"].values())
    checks = {
        "peak_rps": {"target": f">= {TARGET_PEAK:g}", "measured": results["peak"]["rate_per_s"],
                     "met": results["peak"]["rate_per_s"] >= TARGET_PEAK},
        "p99_ms_at_rate": {"target": f"<= {TARGET_P99_MS:g}", "measured": results["open"]["p99_ms"],
                           "met": (results["open"]["p99_ms"] or 1e9) <= TARGET_P99_MS},
        "errors": {"target": "0", "measured": sum(results[k]["error_count"]
                                                   for k in ("peak", "open", "peak_without_sse")),
                   "met": all(results[k]["error_count"] == 0
                              for k in ("peak", "open", "peak_without_sse"))},
        "dropped_sentences": {"target": "0",
                              "measured": b["fed"] - b["engine_sentences"],
                              "met": b["fed"] == total_accepted == b["engine_sentences"]},
    }  # fmt: skip
    results["checks"] = checks
    write_result("api_load", results, "python -m bench.api_load " + " ".join(argv or []))
    for k, v in checks.items():
        print(f"{k}: {v['measured']} (target {v['target']}): {'met' if v['met'] else 'MISSED'}")
    print(f"books: fed {b['fed']}, accepted {total_accepted}, engine {b['engine_sentences']}")
    # figures that miss are reported; the exit status says whether something is broken
    return 0 if checks["errors"]["met"] and checks["dropped_sentences"]["met"] else 1


def floor(args: argparse.Namespace) -> dict[str, Any]:
    """The same load against a trivial HTTP server (``bench._rawhttp``): what the generator,
    the loopback and the machine cost, with no web framework."""
    raw = helper("_rawhttp")
    assert raw.stdout is not None and raw.stdin is not None
    base = f"http://127.0.0.1:{raw.stdout.readline().split()[1]}"
    try:
        return {
            "peak": _loadgen(base, "-", "--mode", "closed", "--conns", str(args.peak_conns),
                             "--seconds", str(min(5.0, args.peak_seconds)), path="/"),
            "open": _loadgen(base, "-", "--mode", "open", "--rate", str(args.rate), "--conns",
                             "32", "--seconds", str(min(10.0, args.seconds)), path="/"),
        }  # fmt: skip
    finally:
        raw.stdin.close()
        raw.wait(10)


def _metric(base: str, name: str) -> float | None:
    import httpx

    for line in httpx.get(base + "/api/v1/metrics", timeout=10).text.splitlines():
        if line.startswith(name + " "):
            return float(line.split()[1])
    return None


def _fmt(r: dict[str, Any]) -> str:
    return (
        f"{r['rate_per_s']:,.0f} req/s, p50 {r['p50_ms']} ms, p90 {r['p90_ms']} ms, "
        f"p99 {r['p99_ms']} ms, "
        f"max {r['max_ms']} ms, errors {r['error_count']} ({r['requests']} requests)"
    )


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
