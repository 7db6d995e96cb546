"""Footprint: CPU and memory of ``satcompass serve`` fed a recorded stream over TCP, next to a
Signal K server fed the very same bytes at the same time.

A feeder process (``bench._feeder``) plays a recorded ``day`` (``satcompass simulate --scenario
day --log``: the compass's HDG at 10 Hz, GGA + RMC at 1 Hz, the ACU's PSATS at 1 Hz: 13
sentences/s) on three TCP ports, one per device. A real ``satcompass serve --config FILE``
(three TCP sources, one UDP output) and a real ``signalk-server`` (three ``providers/simple``
NMEA 0183 TCP providers in its ``settings.json``) both connect to it, so both get every byte.

Phases, each after a few seconds of warm-up:

- ``nominal``: the log at its own pace (13 sentences/s), 30 s;
- ``1000/s`` and ``5000/s``: the log sped up to that many sentences per second, 20 s each;
- ``day``: the rest of the day played at 5,000 sentences/s, RSS sampled every second:
  growth after warm-up means a leak.

CPU is the change of ``utime + stime`` in ``/proc/PID/stat`` over the measured interval, as a
percentage of one core; RSS is ``VmRSS`` from ``/proc/PID/status``. Signal K is installed on
first use with ``npm install --prefix var/bench/signalk signalk-server`` (git-ignored; skipped
with a note when npm is not available).

Run: ``.venv/bin/python -m bench.footprint [--no-signalk] [--seconds S]``.
Targets: CPU <= 3 % of one core at nominal rates and at most half of Signal K's at every rate;
RSS <= 150 MB and flat. Writes ``var/bench/footprint.json``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import subprocess
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import httpx

from bench._common import (
    VAR,
    cpu_seconds,
    free_port,
    helper,
    rss_bytes,
    satcompass,
    stop,
    toml,
    write_result,
)

NOMINAL_PER_S = 13.0
TARGET_NOMINAL_CPU_PCT = 3.0
TARGET_RSS_MB = 150.0
SIGNALK_DIR = VAR / "signalk"
SIGNALK_BIN = SIGNALK_DIR / "node_modules" / "signalk-server" / "bin" / "signalk-server"


def day_log(path: Path) -> Path:
    if not path.exists():
        from app.sim.command import write_log
        from app.sim.simulator import Simulator

        path.parent.mkdir(parents=True, exist_ok=True)
        sim = Simulator("day", seed=0)
        with path.open("w") as f:
            write_log(sim, sim.scenario.duration_s, f, None)
    return path


def ensure_signalk() -> str | None:
    """Install signalk-server into var/bench/signalk on first use; None when not possible."""
    if SIGNALK_BIN.exists():
        return None
    npm = shutil.which("npm")
    if npm is None or shutil.which("node") is None:
        return "node/npm not installed"
    SIGNALK_DIR.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(
        [npm, "install", "--no-audit", "--no-fund", "--prefix", str(SIGNALK_DIR),
         "signalk-server"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    if r.returncode != 0 or not SIGNALK_BIN.exists():
        return f"npm install signalk-server failed: {r.stderr.strip()[-300:]}"
    return None


def signalk_version() -> str:
    pkg = SIGNALK_DIR / "node_modules" / "signalk-server" / "package.json"
    return str(json.loads(pkg.read_text()).get("version", "?"))


@contextlib.contextmanager
def signalk(work: Path, ports: dict[str, int]) -> Iterator[subprocess.Popen[bytes]]:
    """A Signal K server with one NMEA 0183 TCP provider per device port."""
    cfg = work / "signalk-config"
    if cfg.exists():
        shutil.rmtree(cfg)
    cfg.mkdir(parents=True)
    settings = {
        "interfaces": {"nmea-tcp": False, "tcp": False},
        "mdns": False,
        "ssl": False,
        "pipedProviders": [
            {
                "id": f"{role}-tcp",
                "enabled": True,
                "pipeElements": [
                    {
                        "type": "providers/simple",
                        "options": {
                            "logging": False,
                            "type": "NMEA0183",
                            "subOptions": {"type": "tcp", "host": "127.0.0.1", "port": port},
                        },
                    }
                ],
            }
            for role, port in ports.items()
        ],
    }
    (cfg / "settings.json").write_text(json.dumps(settings, indent=2))
    (cfg / "package.json").write_text('{"name": "signalk-bench-config", "version": "0.0.0"}')
    port = free_port()
    log = (work / "signalk.log").open("wb")
    env = {**os.environ, "PORT": str(port), "SIGNALK_NODE_CONFIG_DIR": str(cfg)}
    proc = subprocess.Popen(
        [shutil.which("node") or "node", str(SIGNALK_BIN), "-c", str(cfg)],
        stdout=log, stderr=subprocess.STDOUT, env=env, cwd=str(work),
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"signalk-server exited ({proc.returncode})")
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"http://127.0.0.1:{port}/signalk", timeout=1).status_code == 200:
                    break
            if time.monotonic() > deadline:
                raise RuntimeError("signalk-server not ready in 60 s")
            time.sleep(0.2)
        yield proc
    finally:
        stop(proc)
        log.close()


class Meter:
    """CPU and RSS of some processes over one interval."""

    def __init__(self, pids: dict[str, int]) -> None:
        self.pids = pids
        self.t0 = time.monotonic()
        self.c0 = {k: cpu_seconds(p) for k, p in pids.items()}

    def read(self) -> dict[str, dict[str, float]]:
        dt = time.monotonic() - self.t0
        return {
            k: {
                "cpu_pct": round(100.0 * (cpu_seconds(p) - self.c0[k]) / dt, 2),
                "rss_mb": round(rss_bytes(p) / 1e6, 1),
            }
            for k, p in self.pids.items()
        }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.footprint", description=__doc__)
    ap.add_argument("--no-signalk", action="store_true")
    ap.add_argument("--seconds", type=float, default=20.0, help="per fast phase")
    ap.add_argument("--nominal-seconds", type=float, default=30.0)
    ap.add_argument("--warmup", type=float, default=5.0)
    ap.add_argument("--day-rate", type=float, default=5000.0)
    args = ap.parse_args(argv)
    work = VAR / "footprint"
    work.mkdir(parents=True, exist_ok=True)
    log = day_log(VAR / "day.log")
    n_log = sum(1 for line in log.open() if line[:1].isdigit())
    sk_note = "disabled (--no-signalk)" if args.no_signalk else ensure_signalk()
    feeder = helper("_feeder", str(log))
    assert feeder.stdin is not None and feeder.stdout is not None
    ports = {k: int(v) for k, v in (kv.split("=") for kv in feeder.stdout.readline().split()[1:])}

    def cmd(line: str) -> str:
        assert feeder.stdin is not None and feeder.stdout is not None
        feeder.stdin.write(line + "\n")
        feeder.stdin.flush()
        return feeder.stdout.readline()

    sources = [
        {"name": f"{role}-tcp", "role": role, "kind": "tcp", "host": "127.0.0.1", "port": port}
        for role, port in ports.items()
    ]
    outputs = [{"name": "radar", "kind": "udp", "host": "127.0.0.1", "port": 9, "rate_hz": 10}]
    result: dict[str, Any] = {"args": vars(args), "log_sentences": n_log, "phases": {}}
    with contextlib.ExitStack() as stack:
        sc = stack.enter_context(satcompass(work, toml(sources=sources, outputs=outputs)))
        pids = {"satcompass": sc.pid}
        if sk_note is None:
            sk = stack.enter_context(signalk(work, ports))
            pids["signalk"] = sk.pid
            result["signalk_version"] = signalk_version()
        else:
            result["signalk_skipped"] = sk_note
        clients = len(pids)
        result["feeder_clients"] = cmd(f"wait {clients}").strip()
        token = sc.token("read")
        idle = Meter(pids)
        time.sleep(3)
        result["idle"] = idle.read()
        phases = [("nominal", NOMINAL_PER_S, args.nominal_seconds),
                  ("1000/s", 1000.0, args.seconds), ("5000/s", 5000.0, args.seconds)]  # fmt: skip
        for name, rate, seconds in phases:
            speed = rate / NOMINAL_PER_S
            cmd(f"play {speed} {args.warmup}")
            before = _accepted(sc, token)
            m = Meter(pids)
            fed = json.loads(cmd(f"play {speed} {seconds}"))
            time.sleep(0.3)
            r = m.read()
            got = _accepted(sc, token) - before
            r["fed_per_s"] = fed["rate_per_s"]
            r["satcompass_accepted"] = got
            r["fed"] = fed["total"]
            result["phases"][name] = r
            print(f"  {name:<8} fed {fed['rate_per_s']:>7,.0f}/s  " + "  ".join(
                f"{k} {v['cpu_pct']:5.2f} % CPU {v['rss_mb']:6.1f} MB"
                for k, v in r.items() if isinstance(v, dict)
            ) + f"  (satcompass accepted {got} of {fed['total']})", flush=True)  # fmt: skip
        # the long run: the rest of the day, fast, RSS every second
        remaining = n_log  # one full day more, from wherever the log stands
        seconds = remaining / args.day_rate
        samples: dict[str, list[float]] = {k: [] for k in pids}
        m = Meter(pids)
        feeder.stdin.write(f"play {args.day_rate / NOMINAL_PER_S} {seconds}\n")
        feeder.stdin.flush()
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            for k, p in pids.items():
                samples[k].append(round(rss_bytes(p) / 1e6, 1))
            time.sleep(1.0)
        fed = json.loads(feeder.stdout.readline())
        day = m.read()
        for k, v in samples.items():
            warm = v[len(v) // 4] if v else 0.0
            day[k]["rss_after_warmup_mb"] = warm
            day[k]["rss_end_mb"] = v[-1] if v else 0.0
            day[k]["rss_max_mb"] = max(v) if v else 0.0
            day[k]["rss_growth_mb"] = round((v[-1] - warm) if v else 0.0, 1)
        day["fed"] = fed["total"]
        day["fed_per_s"] = fed["rate_per_s"]
        day["rss_samples"] = samples
        result["phases"]["day"] = day
        status = sc.get("/api/v1/status", token)
        result["satcompass_engine_errors"] = status["engine_errors"]
        result["satcompass_store"] = status["store"]
        print(f"  day      fed {fed['total']:,} at {fed['rate_per_s']:,.0f}/s  " + "  ".join(
            f"{k} {v['cpu_pct']:.1f} % CPU, RSS {v['rss_after_warmup_mb']} -> {v['rss_end_mb']} MB"
            for k, v in day.items() if isinstance(v, dict) and "cpu_pct" in v
        ), flush=True)  # fmt: skip
    cmd("quit")
    feeder.wait(10)

    checks = _checks(result)
    result["checks"] = checks
    write_result("footprint", result, "python -m bench.footprint " + " ".join(argv or []))
    for k, v in checks.items():
        print(f"{k}: {v['measured']} (target {v['target']}): {'met' if v['met'] else 'MISSED'}")
    # figures that miss are reported; the exit status says whether something is broken
    broken = ("rss_growth_after_warmup_mb", "kept_up_1000/s", "kept_up_5000/s")
    return 0 if all(checks[k]["met"] for k in broken) else 1


def _accepted(sc: Any, token: str) -> int:
    status = sc.get("/api/v1/status", token)
    return int(sum(h["accepted"] + h["ignored"] + h["rejected_total"]
                   for h in status["sources"].values()))  # fmt: skip


def _checks(result: dict[str, Any]) -> dict[str, dict[str, Any]]:
    ph = result["phases"]
    out: dict[str, dict[str, Any]] = {}
    nominal = ph["nominal"]["satcompass"]["cpu_pct"]
    out["cpu_nominal_pct"] = {"target": f"<= {TARGET_NOMINAL_CPU_PCT}", "measured": nominal,
                              "met": nominal <= TARGET_NOMINAL_CPU_PCT}  # fmt: skip
    for name in ("nominal", "1000/s", "5000/s", "day"):
        ours = ph[name]["satcompass"]["cpu_pct"]
        theirs = ph[name].get("signalk", {}).get("cpu_pct")
        out[f"cpu_vs_signalk_{name}"] = {
            "target": "<= 0.5 x Signal K",
            "measured": f"{ours} % vs {theirs} %" if theirs is not None else f"{ours} % (no peer)",
            "ratio": round(ours / theirs, 2) if theirs else None,
            "met": (ours <= 0.5 * theirs) if theirs else None,
        }
    day = ph["day"]["satcompass"]
    out["rss_max_mb"] = {"target": f"<= {TARGET_RSS_MB:g}", "measured": day["rss_max_mb"],
                         "met": day["rss_max_mb"] <= TARGET_RSS_MB}  # fmt: skip
    out["rss_growth_after_warmup_mb"] = {"target": "flat (<= 5 MB)",
                                         "measured": day["rss_growth_mb"],
                                         "met": day["rss_growth_mb"] <= 5.0}  # fmt: skip
    for name in ("1000/s", "5000/s"):
        p = ph[name]
        out[f"kept_up_{name}"] = {"target": "every sentence accepted",
                                  "measured": f"{p['satcompass_accepted']} of {p['fed']}",
                                  "met": p["satcompass_accepted"] >= p["fed"]}  # fmt: skip
    return out


if __name__ == "__main__":
    import sys

    sys.exit(main(sys.argv[1:]))
