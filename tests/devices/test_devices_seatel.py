"""Sea Tel DAC poll protocol: the sans-I/O part, then the poll source against a fake DAC peer
over a real TCP connection and over a real pty (its recycling when the DAC stops answering is a
device-contract test, in test_devices_contract.py)."""

from __future__ import annotations

import asyncio
import contextlib
import os
import tty

import pytest

from app.config import SeaTelSourceConfig
from app.devices import build_source
from app.devices.acu import POLL_PROTOCOLS, PollSource, make_poll_protocol
from app.devices.acu_seatel import FakeDac, SeaTelDac
from app.devices.base import Received
from app.nmea.build import encode_line, hdt, psats, ths
from app.nmea.sentences import PSATS
from tests.conftest import run, until

# ------------------------------------------------------------------------------------------------
# sans-I/O


def test_cycle_of_replies_gives_one_psats_with_the_latest_values() -> None:
    dac = SeaTelDac(lock_threshold=1500)
    assert dac.poll_requests() == [b"%", b"P", b"H"]
    out = dac.feed(b"L2000 RL\r\n>E0430A1355C-012\r\n>R0451H09")  # split mid-reply
    assert [r.text for r in out] == ["L2000 RL", "E0430A1355C-012"]
    assert all(r.status is None and r.reject is None for r in out)
    (h,) = dac.feed(b"04\r\n>")
    assert h.status == PSATS(
        time_s=None,
        mode="T",
        locked=True,
        sat_id=None,
        sat_lon_deg=None,
        az_rel_deg=45.1,
        az_true_deg=135.5,
        hdg_used_deg=90.4,
        el_deg=43.0,
        signal=2000.0,
    )
    assert dac.cross_level_deg == -1.2
    assert h.status is not None and h.status.pointing_rel_deg == 45.1
    # the value the source delivers is the $PSATS wire form of it
    assert psats(h.status).startswith("$PSATS,,T,1,,,45.10,135.50,90.40,43.00,2000.0*")


def test_below_threshold_is_searching_and_stale_values_are_dropped() -> None:
    dac = SeaTelDac(lock_threshold=1500)
    dac.feed(b"L1499\r\n>E0430A1355C0000\r\n>")
    (r,) = dac.feed(b"R0100H0200\r\n")
    assert r.status is not None and r.status.mode == "S" and not r.status.locked
    assert r.status.signal == 1499.0
    # no more % or P replies: after two cycles their values are unknown, never "locked"
    dac.feed(b"L3000\r\n")
    for _ in range(3):
        (r,) = dac.feed(b"R0100H0200\r\n")
    assert r.status is not None
    assert r.status.signal is None and not r.status.locked and r.status.mode == "S"
    assert r.status.el_deg is None and r.status.az_true_deg is None
    assert r.status.az_rel_deg == 10.0


@pytest.mark.parametrize(
    ("reply", "reason"),
    [
        (b"R3600H0000\r\n", "seatel.out_of_range"),
        (b"E0950A0000C0000\r\n", "seatel.out_of_range"),
        (b"DAC-03 VER 4.20\r\n", "seatel.unknown_reply"),
        (b"R12H3\r\n", "seatel.unknown_reply"),
        (b"\x00\x01\x02\r\n", "seatel.garbage"),
    ],
)
def test_bad_replies_are_rejected_with_a_reason(reply: bytes, reason: str) -> None:
    (r,) = SeaTelDac(lock_threshold=1).feed(reply)
    assert r.reject == reason and r.status is None


def test_heading_command_and_registry() -> None:
    dac = SeaTelDac(lock_threshold=1)
    assert dac.heading_command(123.44) == b"B1234"
    assert dac.heading_command(359.96) == b"B0000"
    assert POLL_PROTOCOLS["seatel"] is SeaTelDac
    assert isinstance(make_poll_protocol("seatel", lock_threshold=5), SeaTelDac)
    with pytest.raises(ValueError, match="no poll protocol"):
        make_poll_protocol("kvh")


def test_fake_dac_answers_codes_and_takes_headings_split_across_reads() -> None:
    fake = FakeDac(rel_az_deg=45.0, ship_heading_deg=90.0, el_deg=-1.5, signal=700)
    assert fake.respond(b"H") == b"R0450H0900\r\n>"
    assert fake.respond(b"P%") == b"E-015A1350C0000\r\n>L0700\r\n>"
    assert fake.respond(b"B12") == b""
    assert fake.respond(b"34H") == b"R0450H1234\r\n>"
    assert fake.headings_received == [123.4]


# ------------------------------------------------------------------------------------------------
# over real transports


class FakeDacServer:
    """The fake DAC behind a TCP port (a serial-to-Ethernet converter in front of the DAC)."""

    def __init__(self, fake: FakeDac) -> None:
        self.fake = fake
        self.server: asyncio.Server | None = None
        self.writers: list[asyncio.StreamWriter] = []

    async def start(self) -> int:
        self.server = await asyncio.start_server(self._conn, "127.0.0.1", 0)
        return int(self.server.sockets[0].getsockname()[1])

    async def _conn(self, r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
        self.writers.append(w)
        while data := await r.read(64):
            w.write(self.fake.respond(data))

    async def close(self) -> None:
        assert self.server is not None
        self.server.close()
        for w in self.writers:
            w.transport.abort()
        await self.server.wait_closed()


def test_poll_source_over_tcp_gives_psats_and_sends_heading_as_b_code() -> None:
    async def main() -> None:
        fake = FakeDac(rel_az_deg=45.0, ship_heading_deg=90.0, el_deg=43.0, signal=2000)
        peer = FakeDacServer(fake)
        port = await peer.start()
        got: list[Received] = []
        cfg = SeaTelSourceConfig(
            name="acu", kind="seatel", host="127.0.0.1", port=port, lock_threshold=1500, poll_hz=10
        )
        src = build_source(cfg, got.append)
        assert isinstance(src, PollSource)
        src.start()
        try:
            await until(lambda: len(got) >= 2)
            first = got[-1]
            fake.signal = 1000  # the lock is lost
            n = len(got)
            await until(lambda: len(got) >= n + 2)
            assert await src.write_heading(123.4, b"$HEHDT,123.40,T*00\r\n")
            await until(lambda: fake.headings_received == [123.4])
            # what the runtime writes for a to_acu output (NMEA) is translated, not sent raw
            nmea = encode_line(hdt(200.0, "HE")) + encode_line(ths(200.5, "A", "HE"))
            assert await src.write(nmea)
            assert not await src.write(encode_line(ths(None, "V", "HE")))
            await until(lambda: fake.headings_received == [123.4, 200.5])
            fake.ship_heading_deg = 123.4
            await until(lambda: any(r.result.hdg_used_deg == 123.4 for r in got))  # type: ignore[union-attr]
            h = src.health()
        finally:
            await src.stop()
            await peer.close()
        assert first.role == "acu" and first.source_name == "acu"
        assert first.raw_line.startswith("$PSATS,")
        v = first.result
        assert isinstance(v, PSATS) and v.tracking_locked
        assert (v.az_rel_deg, v.hdg_used_deg, v.az_true_deg, v.el_deg) == (45.0, 90.0, 135.0, 43.0)
        last = got[-1].result
        assert isinstance(last, PSATS) and last.mode == "S" and not last.locked
        assert h["kind"] == "seatel" and h["rejected_total"] == 0 and h["detail"]["replies"] > 6

    run(main)


def test_poll_source_over_a_serial_pty() -> None:
    async def main() -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        fake = FakeDac(rel_az_deg=300.0, ship_heading_deg=10.0, signal=50)
        loop = asyncio.get_running_loop()

        def on_readable() -> None:
            with contextlib.suppress(OSError):
                reply = fake.respond(os.read(master, 256))
                if reply:
                    os.write(master, reply)

        loop.add_reader(master, on_readable)
        got: list[Received] = []
        src = PollSource(
            "acu",
            "acu",
            got.append,
            protocol=SeaTelDac(lock_threshold=40),
            device=os.ttyname(slave),
            poll_hz=10,
        )
        assert src.serial_kw["baudrate"] == 9600  # the DAC-2202 M&C default
        src.start()
        try:
            await until(lambda: len(got) >= 2)
        finally:
            await src.stop()
            loop.remove_reader(master)
            os.close(master)
            os.close(slave)
        v = got[-1].result
        assert isinstance(v, PSATS) and v.tracking_locked
        assert v.az_rel_deg == 300.0 and v.az_true_deg == 310.0 and v.hdg_used_deg == 10.0

    run(main)
