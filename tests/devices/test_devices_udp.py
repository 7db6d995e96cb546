"""UDP sources on real sockets: unicast on 127.0.0.1, multicast on the loopback interface,
IEC 61162-450 style datagrams."""

from __future__ import annotations

import asyncio
import socket
import struct

import pytest

from app.devices.base import Received
from app.devices.udp import UdpSource, unwrap_datagram
from app.nmea.build import hdt, psats
from app.nmea.sentences import HDT, PSATS
from tests.conftest import run, until

STATUS = PSATS(None, "T", True, "KS5", 113.0, 45.0, 135.0, 90.0, 43.0, 12.5)


def test_unwrap_datagram_removes_iec_450_header_and_tag_blocks() -> None:
    a, b = hdt(1.0, "HE"), psats(STATUS)
    dg = b"UdPbC\x00\\s:GP0001,n:42*1A\\" + a.encode() + b"\r\n\\n:43*2B\\" + b.encode() + b"\r\n"
    assert unwrap_datagram(dg) == f"{a}\r\n{b}\r\n".encode()
    assert unwrap_datagram(a.encode()) == f"{a}\r\n".encode()  # no CR LF at the end
    assert unwrap_datagram(b"\\unterminated tag") == b"\\unterminated tag\r\n"


def test_udp_unicast_datagrams_450_and_write_back_to_sender() -> None:
    async def main() -> None:
        got: list[Received] = []
        src = UdpSource("acu", "acu", got.append, host="127.0.0.1", port=0)
        src.start()
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        tx.bind(("127.0.0.1", 0))
        tx.setblocking(False)
        try:
            addr = await src.wait_bound()
            a, b = psats(STATUS), hdt(2.0, "HE")
            tx.sendto(a.encode(), addr)  # bare sentence, no CR LF
            tx.sendto(f"{b}\r\n{b}\r\n".encode(), addr)  # two in one datagram
            tx.sendto(b"UdPbC\x00\\s:AI0001,n:7*00\\" + a.encode() + b"\r\n", addr)
            tx.sendto(b"random junk\r\n", addr)
            await until(lambda: len(got) == 4)
            assert [r.raw_line for r in got] == [a, b, b, a]
            assert isinstance(got[0].result, PSATS) and got[0].result.tracking_locked
            assert isinstance(got[1].result, HDT)
            assert src.health()["rejected"] == {"framing.garbage": 1}  # the junk, not the tag
            # the corrected heading goes back to whoever sent us data
            assert await src.write(b"$HEHDT,3.00,T*00\r\n")
            loop = asyncio.get_running_loop()
            data = await asyncio.wait_for(loop.sock_recv(tx, 100), 2)
            assert data == b"$HEHDT,3.00,T*00\r\n"
        finally:
            await src.stop()
            tx.close()

    run(main)


def test_udp_write_with_reply_to_and_before_any_sender() -> None:
    async def main() -> None:
        rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rx.bind(("127.0.0.1", 0))
        rx.setblocking(False)
        lone = UdpSource("x", "acu", lambda r: None, host="127.0.0.1", port=0)
        src = UdpSource(
            "acu", "acu", lambda r: None, host="127.0.0.1", port=0, reply_to=rx.getsockname()
        )
        lone.start()
        src.start()
        try:
            await src.wait_bound()
            await lone.wait_bound()
            assert await lone.write(b"nobody\r\n") is False  # no sender seen, no reply_to
            assert await src.write(b"hello\r\n") is True
            loop = asyncio.get_running_loop()
            assert await asyncio.wait_for(loop.sock_recv(rx, 100), 2) == b"hello\r\n"
        finally:
            await src.stop()
            await lone.stop()
            rx.close()

    run(main)


def test_udp_multicast_group_on_loopback() -> None:
    group = "239.192.17.5"

    async def main() -> None:
        got: list[Received] = []
        src = UdpSource("gyro", "compass", got.append, port=0, group=group, interface="127.0.0.1")
        src.start()
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            try:
                _, port = await asyncio.wait_for(src.wait_bound(), 2)
            except TimeoutError:
                pytest.skip(f"cannot join a multicast group here: {src.health()['last_error']}")
            tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
            tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, struct.pack("b", 1))
            tx.sendto((hdt(77.0, "HE") + "\r\n").encode(), (group, port))
            await until(lambda: len(got) == 1)
            assert got[0].raw_line == hdt(77.0, "HE")
            assert src.health()["detail"]["listen"] == f"{group}:{port} on 127.0.0.1"
        finally:
            await src.stop()
            tx.close()

    run(main)


def test_udp_silence_recycles_the_socket_and_keeps_receiving() -> None:
    async def main() -> None:
        port = _free_udp_port()
        got: list[Received] = []
        src = UdpSource(
            "gps", "compass", got.append, host="127.0.0.1", port=port, no_data_timeout_s=0.2
        )
        src.start()
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            await src.wait_bound()
            await until(lambda: src.health()["connects"] >= 2, within=2)
            assert src.health()["last_error"] == "no data for 0.2 s"
            await until(lambda: src.state == "up")
            tx.sendto((hdt(5.0, "HE") + "\r\n").encode(), ("127.0.0.1", port))
            await until(lambda: len(got) == 1)
        finally:
            await src.stop()
            tx.close()

    run(main)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
