"""A battery of 50 vehicles through one local mosquitto to one ``satcompass fleet``.

What runs, for real: Debian's mosquitto on 127.0.0.1 (authentication on, as the tests start
it: tests/broker.py), a ``satcompass fleet`` server subprocess (its subscriber, its history
database), and 50 of our :class:`app.outputs.mqtt.MqttPublisher` in this process, each with
its own SQLite store. What stands in for each vehicle's engine: a heading and a status that
change (a new heading every publish, the mode flipping between A and E every 10 s), and an
operator action recorded in the vehicle's store every ``--action-every`` seconds (the audit
entry the publisher forwards, as a correction or an alarm would be).

Figures:
- **change → fleet**: from the moment an action is durably recorded in a vehicle's store to
  the moment the fleet instance has it (its history row's ``received_at``: what its page
  shows at its next refresh, every 2 s). p50 / p99 / max.
- **publisher CPU per vehicle**: this process's CPU over the run, less a baseline run of the
  same vehicles without publishers (same process, same length, run first), over 50 vehicles,
  as % of one core.
- **broker CPU** and **fleet CPU**: mosquitto's and the fleet server's CPU over the run, % of one
  core.

Run: ``.venv/bin/python -m bench.fleet [--vehicles 50] [--seconds 60]``.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sqlite3
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bench._common import ROOT, cpu_seconds, summary_ms, write_result

sys.path.insert(0, str(ROOT))  # tests.broker (the broker the tests start) and tests.serving
from tests.broker import MOSQUITTO, PASSWORD, USER, Broker
from tests.serving import ADMIN_PASSWORD, serve, wait_until


class FakeVehicle:
    """A heading and a status that change, and a store that gets operator actions."""

    def __init__(self, name: str, db: Path) -> None:
        from app.store import Store

        self.name = name
        self.store = Store(db)
        self.heading_deg = 100.0
        self.t0 = time.time()

    def heading(self) -> dict[str, Any]:
        self.heading_deg = (self.heading_deg + 0.01) % 360.0
        mode = "A" if int((time.time() - self.t0) // 10) % 2 == 0 else "E"
        return {"time": None, "heading_deg": self.heading_deg, "mode": mode,
                "uncertainty_deg": 0.2, "correction_deg": 1.5}  # fmt: skip

    def status(self) -> dict[str, Any]:
        h = self.heading()
        return {"heading": h, "state": "applied", "step": "applied", "alarms": [],
                "applied": {"id": 1, "value_deg": 1.5, "source": "measured",
                            "t_applied": self.t0, "t_verified": self.t0}}  # fmt: skip

    def act(self) -> None:
        self.store.record_action(author="bench", action="override", reason=f"t0={time.time():.6f}")


async def drive(vehicles: list[FakeVehicle], seconds: float, action_every: float,
                publishers: list[Any]) -> None:  # fmt: skip
    for p in publishers:
        p.start()
    end = time.monotonic() + seconds
    n = len(vehicles)
    i = 0
    while time.monotonic() < end:
        v = vehicles[i % n]
        await asyncio.to_thread(v.act)
        i += 1
        await asyncio.sleep(action_every / n)
        for v2 in vehicles:  # what the heading path costs the vehicle without a publisher
            v2.heading()
    for p in publishers:
        await p.stop()


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.fleet")
    ap.add_argument("--vehicles", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--action-every", type=float, default=5.0, help="per vehicle, seconds")
    args = ap.parse_args(argv)
    if not Path(MOSQUITTO).exists():
        print("bench.fleet: needs Debian's mosquitto (scripts/system-deps.sh)", file=sys.stderr)
        return 1
    from app.config import MqttConfig
    from app.outputs.mqtt import MqttPublisher

    tmp = Path(tempfile.mkdtemp(prefix="bench-fleet-"))
    broker = Broker()
    broker.start()
    assert broker.proc is not None
    cfg_path = tmp / "fleet.toml"
    cfg_path.write_text(f'[mqtt]\nurl = "{broker.url}"\nusername = "{USER}"\n'
                        f'password = "{PASSWORD}"\n', encoding="utf-8")  # fmt: skip
    (tmp / "fleet").mkdir()
    try:
        with serve(tmp / "fleet", scenario=None, command="fleet", db=tmp / "fleet" / "fleet.db",
                   args=("--config", str(cfg_path)),
                   env={"SATCOMPASS_ADMIN_PASSWORD": ADMIN_PASSWORD}) as fleet:  # fmt: skip
            vehicles = [
                FakeVehicle(f"v{i:02d}", tmp / f"v{i:02d}.db") for i in range(args.vehicles)
            ]
            # baseline: the same vehicles, the same actions, no publishers
            c0 = cpu_seconds(os.getpid())
            asyncio.run(drive(vehicles, args.seconds, args.action_every, []))
            base_cpu = cpu_seconds(os.getpid()) - c0
            mark = time.time()
            pubs = [
                MqttPublisher(
                    MqttConfig(url=broker.url, vehicle=v.name, username=USER, password=PASSWORD),
                    store=v.store,
                    cursor_path=tmp / f"{v.name}.cursor.json",
                    heading=v.heading,
                    status=v.status,
                    row=_row,
                )
                for v in vehicles
            ]
            for p in pubs:  # start from now: the baseline's actions are not part of the run
                p.cursor.save(p.store.max_audit_id())
            b0, f0, c0 = (
                cpu_seconds(broker.proc.pid),
                cpu_seconds(fleet.proc.pid),
                cpu_seconds(os.getpid()),
            )
            asyncio.run(drive(vehicles, args.seconds, args.action_every, pubs))
            run_cpu = cpu_seconds(os.getpid()) - c0
            broker_cpu = cpu_seconds(broker.proc.pid) - b0
            fleet_cpu = cpu_seconds(fleet.proc.pid) - f0
            expected = sum(
                v.store.count_actions(since_t=mark) for v in vehicles
            )  # fmt: skip
            hist = Path(f"{tmp / 'fleet' / 'fleet.db'}.history.db")

            def received() -> list[tuple[float, str]]:
                with sqlite3.connect(f"file:{hist}?mode=ro", uri=True, timeout=30) as c:
                    return [(r[0], r[1]) for r in c.execute(
                        "SELECT received_at, json_extract(data_json, '$.reason') FROM events"
                        " WHERE kind = 'actions' AND received_at >= ?", (mark,))]  # fmt: skip

            rows = wait_until(lambda: r if len(r := received()) >= expected else None, 60)
            lat_ns = [int((t - float(reason.split("=", 1)[1])) * 1e9) for t, reason in rows
                      if reason and reason.startswith("t0=")]  # fmt: skip
            for v in vehicles:
                v.store.close()
    finally:
        broker.close()
    secs = args.seconds
    lat = summary_ms(lat_ns)
    result = {
        "vehicles": args.vehicles,
        "seconds": secs,
        "actions": expected,
        "delivered": len(lat_ns),
        "change_to_fleet": lat,
        "publisher_cpu_pct_per_vehicle": round(
            100 * (run_cpu - base_cpu) / secs / args.vehicles, 3
        ),
        "bench_process_cpu_pct": {
            "baseline": round(100 * base_cpu / secs, 2),
            "with_publishers": round(100 * run_cpu / secs, 2),
        },
        "broker_cpu_pct": round(100 * broker_cpu / secs, 2),
        "fleet_cpu_pct": round(100 * fleet_cpu / secs, 2),
    }
    print(
        f"{args.vehicles} vehicles, {secs:.0f} s: {len(lat_ns)}/{expected} actions at the fleet; "
        f"change→fleet p50 {lat['p50_ms']} ms, p99 {lat['p99_ms']} ms, max {lat['max_ms']} ms; "
        f"publisher CPU {result['publisher_cpu_pct_per_vehicle']} % of a core per vehicle; "
        f"broker {result['broker_cpu_pct']} %, fleet {result['fleet_cpu_pct']} %"
    )
    write_result("fleet", result, "python -m bench.fleet " + " ".join(argv or []))
    return 0 if len(lat_ns) >= expected else 1


def _row(obj: Any) -> dict[str, Any]:
    from dataclasses import asdict

    return asdict(obj)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
