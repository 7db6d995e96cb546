"""`satcompass replay` of a recorded log makes the corrections `satcompass serve` makes when the
same log reaches it live: a real server on 127.0.0.1 reading the three devices from its TCP
sources, against the replay of the same lines, both started from the same database.

The log is noise-free (every sentence within a deployment says the same), so the exact moment
a window opens cannot move a value: what is compared is the wiring — the deviation curve
learned from the first deployment's satellite-verified corrections must give the second
deployment the same estimated correction before lock, in both."""

from __future__ import annotations

import json
import math
import shutil
import socket
import threading
import time
from pathlib import Path

import pytest

from app.cli import main
from app.nmea.logfile import LogRecord, iter_log
from app.store import Store
from tests.loggen import Deployment, Scenario, generate
from tests.serving import serve, wait_until

ENGINE = {"settle_s": 1.0, "window_samples": 5, "results_required": 2}


def _dev(h: float) -> float:
    return 2.0 + 1.5 * math.sin(math.radians(h)) - 0.8 * math.cos(math.radians(2 * h))


def _deployment(lat: float, lon: float, heading: float) -> Deployment:
    # lock 3 s after the stop, dropped again at 6 s: the windows (and so the number of
    # deviation samples) are decided by the ACU's own stream, not by when the GPS says "moving"
    return Deployment(
        lat, lon, heading, duration_s=12.0, acu_search_at=0.5, acu_track_at=1.0,
        acu_lock_at=3.0, lock_drops=[(6.0, 12.5)],
    )  # fmt: skip


def _scenario() -> Scenario:
    return Scenario(
        [_deployment(38.2, 128.6, 60.0), _deployment(38.204, 128.603, 240.0)],
        drive_s=8.0,
        deviation=_dev,
        compass_noise_deg=0.0,
        pointing_noise_deg=0.0,
        gps_noise_m=0.0,
        elevation_noise_deg=0.0,
        acu_hz=10.0,
        gps_hz=2.0,
        seed=5,
    )


def _seed_db(path: Path, t0: float) -> None:
    """A shelter's database with a good curve that is 0.4° off this compass: what the first
    deployment teaches moves the estimate at the second."""
    store = Store(path)
    for i, h in enumerate(range(0, 360, 45)):
        store.add_deviation_sample(
            t=t0 - 86400.0 * (10 - i),
            compass_deg=float(h),
            correction_deg=-_dev(h) + 0.4,
            deployment_id=f"seed-{i}",
        )
    store.close()


class Devices:
    """Three TCP servers on 127.0.0.1 (compass, gps, acu) that the satcompass TCP sources
    connect to; play() sends each record on its channel at its time in the log."""

    def __init__(self) -> None:
        self.listeners = {}
        for ch in ("compass", "gps", "acu"):
            s = socket.create_server(("127.0.0.1", 0))
            s.settimeout(60.0)
            self.listeners[ch] = s
        self.ports = {ch: s.getsockname()[1] for ch, s in self.listeners.items()}
        self.conns: dict[str, socket.socket] = {}
        self.done = threading.Event()
        self.error: BaseException | None = None

    def play(self, records: list[LogRecord]) -> None:
        try:
            for ch, s in self.listeners.items():
                self.conns[ch], _ = s.accept()
            start = time.monotonic() + 0.5
            t0 = records[0].t
            for r in records:
                delay = start + (r.t - t0) - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                self.conns[r.channel].sendall(r.sentence.encode() + b"\r\n")
        except BaseException as e:  # reported by the test
            self.error = e
        finally:
            self.done.set()

    def close(self) -> None:
        for s in [*self.conns.values(), *self.listeners.values()]:
            s.close()


def _config(path: Path, ports: dict[str, int]) -> None:
    lines = ["[engine]", *(f"{k} = {v!r}" for k, v in ENGINE.items())]
    for ch, port in ports.items():
        lines += [
            "[[sources]]",
            f'name = "{ch}"',
            f'role = "{ch}"',
            'kind = "tcp"',
            'host = "127.0.0.1"',
            f"port = {port}",
            "no_data_timeout_s = 0",
        ]
    path.write_text("\n".join(lines) + "\n")


def _served_corrections(db: Path) -> list[tuple[str, str, str]]:
    store = Store(db)
    try:
        rows = store.list_proposals(limit=1000)
    finally:
        store.close()
    rows.sort(key=lambda p: p.id)
    return [
        (p.status, f"{p.value_deg:+.3f}", "estimated" if p.method == "deviation" else "satellite")
        for p in rows
    ]


def _replayed_corrections(out: dict) -> list[tuple[str, str, str]]:  # type: ignore[type-arg]
    return [
        (c["status"], f"{c['value_deg']:+.3f}", "satellite" if c["ref_az_deg"] else "estimated")
        for c in out["corrections"]
    ]


@pytest.mark.timeout(240)
def test_serve_fed_a_log_over_tcp_and_replay_of_it_make_the_same_corrections(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sc = _scenario()
    log = generate(sc)
    log_path = tmp_path / "run.log"
    log_path.write_text(log.text(), encoding="utf-8")
    seed = tmp_path / "seed.db"
    _seed_db(seed, sc.t0)

    devices = Devices()
    cfg = tmp_path / "serve.toml"  # replay reads its [engine] table, serve all of it
    _config(cfg, devices.ports)

    # replay, from the seeded database (which it must not change)
    before = seed.read_bytes()
    assert main(["replay", str(log_path), "--json", "--db", str(seed), "--config", str(cfg)]) == 0
    replayed = json.loads(capsys.readouterr().out)
    assert seed.read_bytes() == before
    want = _replayed_corrections(replayed)
    estimates = [c for c in want if c[2] == "estimated"]
    verified = [c for c in want if c[2] == "satellite"]
    assert len(estimates) == 2 and len(verified) == 2, want
    assert all(c[0] == "applied" for c in want)

    # serve, from a copy of the same database, fed the same lines over TCP at their pace
    served_db = tmp_path / "served.db"
    shutil.copy(seed, served_db)
    records = [r for r in iter_log(log.lines) if isinstance(r, LogRecord)]
    player = threading.Thread(target=devices.play, args=(records,), daemon=True)
    try:
        with serve(tmp_path, scenario=None, db=served_db, args=("--config", str(cfg))) as srv:
            player.start()
            assert devices.done.wait(records[-1].t - records[0].t + 90.0), srv.log_tail()
            assert devices.error is None, devices.error
            wait_until(lambda: len(_served_corrections(served_db)) >= len(want), 30.0)
            time.sleep(1.0)  # nothing more is on its way (a later row would show up here)
    finally:
        devices.close()
    got = _served_corrections(served_db)
    assert got == want, srv.log_tail()
    # the deviation learning: the second estimate is not the seeded curve's alone (the compass
    # heading it was evaluated at is in the store's row)
    from app.engine.deviation import fit

    seeded_only = fit([(float(h), -_dev(h) + 0.4) for h in range(0, 360, 45)])
    store = Store(served_db)
    try:
        est_rows = [p for p in store.list_proposals(limit=1000) if p.method == "deviation"]
    finally:
        store.close()
    est_rows.sort(key=lambda p: p.id)
    c2 = est_rows[-1].compass_deg
    assert c2 is not None
    assert abs(seeded_only.predict(c2) - est_rows[-1].value_deg) > 0.01
