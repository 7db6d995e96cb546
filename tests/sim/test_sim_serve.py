"""The simulator served over real transports: pseudo-terminals and TCP on 127.0.0.1.

Consumed by plain readers (os.read on the pty slave, asyncio streams) and by the real device
sources of app/devices. The simulator runs faster than real time (``speed``) so a test gets
its sentences quickly; nothing here asserts on timing.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Awaitable, Callable
from pathlib import Path

import pynmea2

from app.devices.base import Received
from app.devices.serial_port import SerialSource
from app.devices.tcp import TcpClientSource
from app.nmea.build import encode_line, hdt
from app.nmea.framing import Framer
from app.nmea.logfile import LogRecord, iter_log
from app.nmea.parse import parse
from app.nmea.sentences import PSATS, Rejected
from app.sim.serve import SimulatorServer
from app.sim.simulator import ROLES, Simulator
from tests.conftest import ROOT

DEADLINE_S = 120.0  # a limit on conditions, generous: the machine may be busy


def _run(coro: Callable[[], Awaitable[None]]) -> None:
    asyncio.run(asyncio.wait_for(coro(), timeout=DEADLINE_S + 10))


def _valid(line: str) -> bool:
    if line.startswith("$PSATS"):
        return isinstance(parse(line), PSATS)
    pynmea2.parse(line, check=True)
    return True


async def _read_pty(path: str, want: int) -> list[str]:
    """A plain reader: open the slave like a serial port and read bytes."""
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    framer = Framer()
    lines: list[str] = []
    try:
        end = time.monotonic() + DEADLINE_S
        while len(lines) < want and time.monotonic() < end:
            try:
                lines += framer.feed(os.read(fd, 4096))
            except BlockingIOError:
                await asyncio.sleep(0.02)
    finally:
        os.close(fd)
    return lines


def test_ptys_carry_each_devices_sentences_to_a_plain_reader() -> None:
    async def main() -> None:
        async with SimulatorServer(Simulator("field-check", seed=0), speed=20.0) as server:
            paths = server.open_ptys()
            assert set(paths) == set(ROLES) and all(p.startswith("/dev/") for p in paths.values())
            await server.start()
            got = await asyncio.gather(*(_read_pty(paths[r], 12) for r in ROLES))
        by_role = dict(zip(ROLES, got, strict=True))
        assert len(by_role["compass"]) >= 12 and all("HDG" in x for x in by_role["compass"])
        assert any("GGA" in x for x in by_role["gps"]) and any("RMC" in x for x in by_role["gps"])
        assert all(x.startswith("$PSATS") for x in by_role["acu"])
        assert all(_valid(x) for lines in got for x in lines)

    _run(main)


def test_tcp_servers_carry_each_devices_sentences_and_the_acu_takes_a_fed_heading() -> None:
    async def main() -> None:
        async with SimulatorServer(Simulator("field-check", seed=0), speed=20.0) as server:
            addrs = await server.serve_tcp("127.0.0.1", 0)
            assert set(addrs) == set(ROLES) and all(h == "127.0.0.1" for h, _ in addrs.values())
            conns = {r: await asyncio.open_connection(*addrs[r]) for r in ROLES}
            await server.start()
            lines: dict[str, list[str]] = {r: [] for r in ROLES}
            for role, (reader, _) in conns.items():
                framer = Framer()
                while len(lines[role]) < 10:
                    lines[role] += framer.feed(await reader.read(4096))
            # a consumer sends the ACU its corrected heading, as the runtime's output would
            reader, writer = conns["acu"]
            writer.write(encode_line(hdt(77.25, "HE")))
            await writer.drain()
            framer = Framer()
            fed = None
            while fed is None:
                for x in framer.feed(await reader.read(4096)):
                    v = parse(x)
                    if isinstance(v, PSATS) and v.hdg_used_deg == 77.25:
                        fed = v
            assert server.counters.fed_headings == 1
            for _, w in conns.values():
                w.close()
        assert all(_valid(x) for role in ROLES for x in lines[role])
        assert all(x.startswith("$PSATS") for x in lines["acu"])

    _run(main)


def test_a_control_changes_what_the_served_acu_sends() -> None:
    async def main() -> None:
        sim = Simulator("demo", seed=0)
        sim.step_until(45.0)  # start from a tracking, locked antenna
        async with SimulatorServer(sim, speed=10.0) as server:
            addrs = await server.serve_tcp("127.0.0.1", {"acu": 0})
            reader, writer = await asyncio.open_connection(*addrs["acu"])
            await server.start()
            framer = Framer()

            async def next_psats() -> PSATS:
                while True:
                    for x in framer.feed(await reader.read(4096)):
                        v = parse(x)
                        if isinstance(v, PSATS):
                            return v

            assert (await next_psats()).tracking_locked
            sim.controls.lose_satellite()
            # the scenario starts at 01:00:00 UTC: skip what was sent before the control
            control_tod = 3600.0 + sim.now
            v = await next_psats()
            while v.time_s is not None and v.time_s <= control_tod:
                v = await next_psats()
            assert not v.locked
            writer.close()

    _run(main)


def test_a_tcp_client_that_stops_reading_is_dropped_and_the_others_go_on() -> None:
    async def main() -> None:
        async with SimulatorServer(Simulator("field-check", seed=0), speed=1000.0) as server:
            addrs = await server.serve_tcp("127.0.0.1", 0)
            silent = socket.socket()
            silent.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
            silent.connect(addrs["compass"])  # connects, never reads
            reader, writer = await asyncio.open_connection(*addrs["compass"])
            await server.start()
            framer = Framer()
            got: list[str] = []
            end = time.monotonic() + DEADLINE_S
            while server.counters.dropped["compass"] == 0 and time.monotonic() < end:
                got += framer.feed(await reader.read(65536))
            assert server.counters.dropped["compass"] > 0  # the silent one was cut off...
            for _ in range(20):  # ...while the reading one keeps getting lines
                got += framer.feed(await reader.read(65536))
            assert len(got) > 1000 and all(x.startswith("$IIHDG") for x in got)
            assert server.counters.connections["compass"] == 2
            writer.close()
            silent.close()

    _run(main)


def test_real_device_sources_read_the_simulator_over_pty_and_tcp() -> None:
    async def main() -> None:
        received: list[Received] = []
        async with SimulatorServer(Simulator("gps-dropout", seed=1), speed=20.0) as server:
            paths = server.open_ptys(["compass", "acu"])
            addrs = await server.serve_tcp("127.0.0.1", {"gps": 0})
            sources = [
                SerialSource("compass", "compass", received.append, device=paths["compass"]),
                SerialSource("acu", "acu", received.append, device=paths["acu"], baudrate=9600),
                TcpClientSource(
                    "gps", "gps", received.append, host="127.0.0.1", port=addrs["gps"][1]
                ),
            ]
            for s in sources:
                s.start()
            await server.start()
            end = time.monotonic() + DEADLINE_S
            while time.monotonic() < end:
                roles = {r.role for r in received}
                if roles == set(ROLES) and sum(r.role == "acu" for r in received) >= 3:
                    break
                await asyncio.sleep(0.05)
            for s in sources:
                await s.stop()
        assert {r.role for r in received} == set(ROLES)
        assert not [r for r in received if isinstance(r.result, Rejected)]
        assert any(isinstance(r.result, PSATS) for r in received)

    _run(main)


# --------------------------------------------------------------------------------------------
# the command


def _cli(*args: str, **kw: object) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "app.cli", "simulate", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,  # type: ignore[call-overload]
    )


def test_simulate_log_writes_a_recorded_log_and_the_truth(tmp_path: Path) -> None:
    log, truth = tmp_path / "fc.log", tmp_path / "fc.jsonl"
    p = _cli(
        "--scenario",
        "field-check",
        "--log",
        str(log),
        "--duration",
        "60",
        "--truth",
        str(truth),
        "--seed",
        "2",
    )
    out, err = p.communicate(timeout=60)
    assert p.returncode == 0, err
    assert "sentences" in out
    records = list(iter_log(log.read_text().splitlines()))
    assert records and all(isinstance(r, LogRecord) for r in records)
    assert {r.channel for r in records if isinstance(r, LogRecord)} == set(ROLES)
    assert max(r.t for r in records if isinstance(r, LogRecord)) <= 60.0
    samples = [json.loads(x) for x in truth.read_text().splitlines()]
    assert len(samples) == 61 and samples[0]["t"] == 0.0
    assert {"heading_deg", "correction_deg", "stationary", "deployment"} <= set(samples[0])
    # same seed, same log
    again = tmp_path / "again.log"
    p = _cli("--scenario", "field-check", "--log", str(again), "--duration", "60", "--seed", "2")
    assert p.wait(timeout=60) == 0
    assert again.read_text() == log.read_text()


def test_simulate_bad_input_is_one_line_and_exit_2() -> None:
    p = _cli("--scenario", "nope", "--log", "-")
    _, err = p.communicate(timeout=60)
    assert p.returncode == 2
    assert err.count("\n") == 1 and "unknown" in err
    p = _cli("--tcp", "compass=1,radar=2")
    _, err = p.communicate(timeout=60)
    assert p.returncode == 2 and "radar" in err


def test_simulate_serves_tcp_and_ptys_and_prints_where() -> None:
    p = _cli("--scenario", "demo", "--pty", "--tcp", "--speed", "10", "--duration", "600")
    try:
        assert p.stdout is not None
        printed = [p.stdout.readline().split() for _ in range(6)]
        ptys = {role: where for role, where in printed[:3]}
        tcp = {role: where for role, where in printed[3:]}
        assert set(ptys) == set(tcp) == set(ROLES)
        assert all(os.path.exists(path) for path in ptys.values())

        async def main() -> None:
            host, port = tcp["acu"].rsplit(":", 1)
            assert host == "127.0.0.1"
            reader, writer = await asyncio.open_connection(host, int(port))
            framer = Framer()
            got: list[str] = []
            while not got:
                got = framer.feed(await reader.read(4096))
            assert isinstance(parse(got[0]), PSATS)
            writer.close()
            compass = await _read_pty(ptys["compass"], 3)
            assert len(compass) >= 3 and all(_valid(x) for x in compass)

        _run(main)
    finally:
        p.terminate()
        p.wait(timeout=120)


def test_simulate_stops_cleanly_on_ctrl_c() -> None:
    p = _cli("--scenario", "demo", "--tcp")
    assert p.stdout is not None
    assert len(p.stdout.readline().split()) == 2
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode in (0, 130)
    assert "Traceback" not in err
