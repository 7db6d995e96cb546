"""Serial sources over real pseudo-terminals (os.openpty): the source opens the slave's path
(or a udev-style symlink to it) with pyserial-asyncio-fast; the test is the device, writing on
the master. Unplugging = closing the pty; replugging = a new pty behind the same symlink."""

from __future__ import annotations

import asyncio
import contextlib
import os
import time
import tty
from pathlib import Path

from app.devices.base import Backoff, Received
from app.devices.serial_port import SerialSource
from app.nmea.build import hdg, hdt
from app.nmea.sentences import HDG
from tests.conftest import run, until


class Pty:
    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)

    def send(self, data: bytes) -> None:
        os.write(self.master, data)

    def read(self) -> bytes:
        try:
            return os.read(self.master, 4096)
        except BlockingIOError:
            return b""

    def close(self) -> None:
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)


def line(h: float) -> bytes:
    return (hdg(h, 0.0, None, "II") + "\r\n").encode()


def test_serial_delivers_lines_split_across_reads_of_the_pty_with_its_settings() -> None:
    """What a serial port adds to the contract (framing and counts: test_devices_contract.py)."""

    async def main() -> None:
        pty = Pty()
        got: list[Received] = []
        src = SerialSource("compass", "compass", got.append, device=pty.path, baudrate=38400)
        src.start()
        try:
            await until(lambda: src.state == "up")
            a = line(101.5)
            pty.send(b"noise" + a[:10])
            await asyncio.sleep(0.05)
            pty.send(a[10:] + b"$IIHDG,1.0,,,,*00\r\n" + line(102.0))
            await until(lambda: len(got) == 3)
        finally:
            await src.stop()
            pty.close()
        assert [r.raw_line for r in got] == [
            a.decode().strip(),
            "$IIHDG,1.0,,,,*00",
            hdg(102.0, 0.0, None, "II"),
        ]
        assert got[0].role == "compass" and got[0].source_name == "compass"
        assert isinstance(got[0].result, HDG) and got[0].result.heading_deg == 101.5
        h = src.health()
        assert h["rejected"] == {"checksum": 1, "framing.garbage": 1}
        assert h["bytes_in"] == len(b"noise") + 2 * len(a) + len(b"$IIHDG,1.0,,,,*00\r\n")
        assert h["detail"]["settings"] == "38400 8N1"

    run(main)


def test_serial_write_reaches_the_device_and_is_refused_when_down(tmp_path: Path) -> None:
    async def main() -> None:
        pty = Pty()
        src = SerialSource("acu", "acu", lambda r: None, device=pty.path)
        missing = SerialSource("acu2", "acu", lambda r: None, device=str(tmp_path / "nothing"))
        src.start()
        missing.start()
        try:
            await until(lambda: src.state == "up")
            out = (hdt(123.4, "HE") + "\r\n").encode()
            assert await src.write(out) is True
            await until(lambda: True)
            received = b""
            t0 = time.monotonic()
            while len(received) < len(out) and time.monotonic() - t0 < 2:
                received += pty.read()
                await asyncio.sleep(0.01)
            assert received == out
            assert await missing.write(out) is False
            assert missing.health()["writes_dropped"] == 1
            assert src.health()["bytes_out"] == len(out)
        finally:
            await src.stop()
            await missing.stop()
            pty.close()

    run(main)


def test_unplug_and_replug_behind_a_symlink_comes_back_within_2_s(tmp_path: Path) -> None:
    async def main() -> None:
        link = tmp_path / "ttyCOMPASS"  # as a udev rule would name it
        pty = Pty()
        link.symlink_to(pty.path)
        got: list[Received] = []
        states: list[str] = []
        src = SerialSource("compass", "compass", got.append, device=str(link))
        src.start()
        try:
            await until(lambda: src.state == "up")
            pty.send(line(10.0))
            await until(lambda: len(got) == 1)
            # unplug: the device disappears (pty closed, node gone)
            pty.close()
            link.unlink()
            await until(lambda: src.state != "up")
            states.append(src.health()["state"])
            assert src.health()["last_error"]
            await asyncio.sleep(0.6)  # stays down, no crash
            assert src.state in ("down", "connecting")
            # replug
            pty2 = Pty()
            link.symlink_to(pty2.path)
            took = await until(lambda: src.state == "up", within=2.0)
            assert took < 2.0
            pty2.send(line(20.0))
            await until(lambda: len(got) == 2, within=1.0)
            h = src.health()
            assert h["connects"] == 2
            assert h["state"] == "up"
        finally:
            await src.stop()
            pty.close()
            if "pty2" in locals():
                pty2.close()
        assert states[0] in ("down", "connecting")
        assert [r.result.heading_deg for r in got] == [10.0, 20.0]  # type: ignore[union-attr]

    run(main)


def test_master_closed_while_node_remains_reconnects_when_device_returns(tmp_path: Path) -> None:
    """The pty's master closes (device end gone) but a node with the same path reappears at
    once: the source sees the I/O error, goes down, and reopens by itself."""

    async def main() -> None:
        link = tmp_path / "ttyGPS"
        pty = Pty()
        link.symlink_to(pty.path)
        got: list[Received] = []
        src = SerialSource(
            "gps", "gps", got.append, device=str(link), backoff=Backoff(initial_s=0.1)
        )
        src.start()
        try:
            await until(lambda: src.state == "up")
            pty.send(line(1.0))
            await until(lambda: len(got) == 1)
            pty2 = Pty()
            link.unlink()
            link.symlink_to(pty2.path)
            pty.close()  # the old handle now fails with EIO
            await until(lambda: src.health()["connects"] == 2, within=2.0)
            pty2.send(line(2.0))
            await until(lambda: len(got) == 2, within=1.0)
            assert src.health()["last_error"]
        finally:
            await src.stop()
            pty.close()
            pty2.close()

    run(main)


def test_open_but_silent_port_is_recycled_by_the_no_data_timeout() -> None:
    """A USB-serial reset can leave a handle that never delivers again: a silent port is
    closed and reopened after no_data_timeout_s, and data flows again afterwards."""

    async def main() -> None:
        pty = Pty()
        got: list[Received] = []
        src = SerialSource("compass", "compass", got.append, device=pty.path, no_data_timeout_s=0.3)
        src.start()
        try:
            await until(lambda: src.state == "up")
            pty.send(line(5.0))
            await until(lambda: len(got) == 1)
            await until(lambda: src.health()["connects"] >= 2, within=2.0)
            assert src.health()["last_error"] == "no data for 0.3 s"
            await until(lambda: src.state == "up")
            pty.send(line(6.0))
            await until(lambda: len(got) == 2, within=1.0)
        finally:
            await src.stop()
            pty.close()

    run(main)


def test_missing_device_costs_no_cpu_and_is_picked_up_when_it_appears(tmp_path: Path) -> None:
    async def main() -> None:
        link = tmp_path / "ttyACU"
        src = SerialSource("acu", "acu", lambda r: None, device=str(link))
        src.start()
        try:
            await asyncio.sleep(0.1)
            cpu0 = time.process_time()
            await asyncio.sleep(1.0)
            cpu = time.process_time() - cpu0
            h = src.health()
            assert h["state"] == "down"
            assert "no such device" in h["last_error"]
            assert h["open_attempts"] == 1  # waits for the node; does not hammer open()
            assert cpu < 0.2, f"{cpu:.3f} s of CPU in 1 s while the device was missing"
            pty = Pty()
            link.symlink_to(pty.path)
            took = await until(lambda: src.state == "up", within=2.0)
            assert took < 1.0
        finally:
            await src.stop()
            if "pty" in locals():
                pty.close()

    run(main)
