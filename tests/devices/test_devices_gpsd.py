"""The gpsd source against a REAL gpsd (Debian package ``gpsd``), started by the test on a free
port (``-N -n -S PORT``) reading a pseudo-terminal the test writes NMEA into; never the
system service. Without gpsd these tests fail when ``CI`` is set and are skipped otherwise."""

from __future__ import annotations

import asyncio
import contextlib
import os
import shutil
import time
import tty
from collections.abc import AsyncIterator

import pytest

from app.devices.base import Received
from app.devices.gpsd import GpsdMapper, GpsdSource
from app.nmea.build import gga, hdt, rmc
from app.nmea.sentences import GGA, HDG, HDT, RMC
from tests.conftest import free_port, run, until

pytestmark = pytest.mark.gpsd

GPSD = shutil.which("gpsd") or ("/usr/sbin/gpsd" if os.path.exists("/usr/sbin/gpsd") else None)


def need_gpsd() -> str:
    if GPSD is None:
        if os.environ.get("CI"):
            pytest.fail("gpsd is not installed (Debian package gpsd; make system-deps)")
        pytest.skip("gpsd is not installed")
    return GPSD


class Gps:
    """A pty standing in for a GNSS receiver, written at 20 Hz by a background task."""

    def __init__(self, lines: list[str]) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.lines = lines
        self._task: asyncio.Task[None] | None = None

    async def _feed(self) -> None:
        while True:
            for line in self.lines:
                with contextlib.suppress(BlockingIOError, OSError):
                    os.write(self.master, (line + "\r\n").encode())
                with contextlib.suppress(BlockingIOError, OSError):
                    os.read(self.master, 4096)  # gpsd's probe strings
                await asyncio.sleep(0.05)

    def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._feed())

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)


@contextlib.asynccontextmanager
async def gpsd(device: str, port: int) -> AsyncIterator[asyncio.subprocess.Process]:
    proc = await asyncio.create_subprocess_exec(
        need_gpsd(),
        "-N",
        "-n",
        "-S",
        str(port),
        device,
        stdout=asyncio.subprocess.DEVNULL,
        stderr=asyncio.subprocess.DEVNULL,
    )
    try:
        t0 = time.monotonic()
        while True:  # until gpsd listens
            try:
                _, w = await asyncio.open_connection("127.0.0.1", port)
                w.close()
                break
            except OSError:
                if proc.returncode is not None or time.monotonic() - t0 > 3:
                    raise AssertionError("gpsd did not start") from None
                await asyncio.sleep(0.05)
        yield proc
    finally:
        if proc.returncode is None:
            proc.terminate()
        try:
            await asyncio.wait_for(proc.wait(), 2)
        except TimeoutError:
            proc.kill()
            await proc.wait()


FIX_GGA = GGA("GP", 45319.0, 37.2057600, 129.3909450, 1, 8, 0.9, 45.0, 20.1)
FIX_RMC = RMC("GP", 45319.0, True, 37.2057600, 129.3909450, 5.5, 84.4, (2026, 3, 12), -8.5, "A")


def test_gpsd_tpv_becomes_gga_and_rmc_values() -> None:
    need_gpsd()

    async def main() -> None:
        dev = Gps([gga(FIX_GGA), rmc(FIX_RMC)])
        port = free_port()
        got: list[Received] = []
        dev.start()
        try:
            async with gpsd(dev.path, port):
                src = GpsdSource("gps", "gps", got.append, host="127.0.0.1", port=port)
                src.start()
                try:
                    # gpsd reports a TPV per cycle; the first ones may precede its 3D fix
                    await until(
                        lambda: (
                            any(isinstance(r.result, RMC) and r.result.date for r in got)
                            and any(isinstance(r.result, GGA) and r.result.alt_m for r in got)
                        ),
                        8,
                    )
                    h = src.health()
                finally:
                    await src.stop()
        finally:
            await dev.close()
        g = next(r.result for r in got if isinstance(r.result, GGA) and r.result.alt_m)
        m = next(r.result for r in got if isinstance(r.result, RMC) and r.result.date)
        assert got[0].raw_line.startswith("$GNGGA,") and got[0].role == "gps"
        assert abs(g.lat_deg - 37.20576) < 1e-7 and abs(g.lon_deg - 129.390945) < 1e-7  # type: ignore[operator]
        assert g.quality == 1
        assert g.alt_m == 45.0 and g.geoid_sep_m == 20.1
        assert m.valid and m.mode == "A"
        assert m.time_s == 45319.0 and m.date == (2026, 3, 12)
        assert m.sog_kn is not None and abs(m.sog_kn - 5.5) < 0.01
        assert m.cog_deg == 84.4
        assert m.variation_deg == -8.5
        assert h["state"] == "up" and h["rejected_total"] == 0
        assert h["detail"]["gpsd_version"]

    run(main, timeout=12)


def test_gpsd_att_heading_becomes_hdt_and_source_survives_a_gpsd_restart() -> None:
    need_gpsd()

    async def main() -> None:
        dev = Gps([hdt(123.4, "GP")])
        port = free_port()
        got: list[Received] = []
        dev.start()
        src = GpsdSource("gyro", "compass", got.append, host="127.0.0.1", port=port)
        try:
            async with gpsd(dev.path, port):
                src.start()
                await until(lambda: any(isinstance(r.result, HDT) for r in got), 8)
            # gpsd gone: the source goes down and keeps trying, without crashing
            await until(lambda: src.state != "up")
            n = len(got)
            async with gpsd(dev.path, port):
                took = await until(lambda: src.state == "up", within=2.0)
                assert took < 2.0
                await until(lambda: len(got) > n, 8)
            h = src.health()
        finally:
            await src.stop()
            await dev.close()
        heads = [r.result for r in got if isinstance(r.result, HDT)]
        assert heads and all(v.heading_deg == 123.4 for v in heads)
        assert all(r.role == "compass" for r in got)
        assert h["connects"] == 2

    run(main, timeout=12)


def test_gpsd_source_never_writes_to_gpsd() -> None:
    async def main() -> None:
        src = GpsdSource("gps", "gps", lambda r: None, port=free_port())
        assert await src.write(b"?DEVICE\n") is False
        assert src.health()["writes_dropped"] == 1

    run(main, timeout=12)


def test_mapper_without_gpsd_handles_no_fix_sky_mheading_and_junk() -> None:
    m = GpsdMapper("gps")
    m.map({"class": "SKY", "hdop": 1.2, "satellites": [{"used": True}, {"used": False}]})
    gga_v, rmc_v = m.map({"class": "TPV", "mode": 1, "lat": 1.0, "lon": 2.0})
    assert isinstance(gga_v, GGA) and gga_v.quality == 0 and gga_v.lat_deg is None
    assert gga_v.satellites == 1 and gga_v.hdop == 1.2
    assert isinstance(rmc_v, RMC) and not rmc_v.valid and rmc_v.mode == "N"
    gga_v, rmc_v = m.map({"class": "TPV", "mode": 3, "status": 2, "lat": 1.0, "lon": 2.0})
    assert isinstance(gga_v, GGA) and gga_v.quality == 2
    assert isinstance(rmc_v, RMC) and rmc_v.mode == "D" and rmc_v.time_s is None
    assert m.map({"class": "TPV", "mode": "3", "lat": "x"})[0].quality == 0  # type: ignore[union-attr]
    assert m.map({"class": "ATT", "heading": 10.0}) == []  # not for a gps role
    c = GpsdMapper("compass")
    out = c.map({"class": "ATT", "heading": 359.5, "mheading": 10.25})
    assert out == [HDT("GN", 359.5), HDG("GN", 10.25, None, None)]
    assert c.map({"class": "TPV", "mode": 3, "lat": 1.0, "lon": 2.0}) == []
