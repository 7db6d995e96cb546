"""TCP client and TCP server sources against real sockets on 127.0.0.1 (OS-chosen ports)."""

from __future__ import annotations

import asyncio
import time

from app.devices.base import Received
from app.devices.tcp import TcpClientSource, TcpServerSource
from app.nmea.build import encode_line, hdt
from app.nmea.sentences import HDT
from tests.conftest import free_port, run, until


class DeviceServer:
    """A device server (think serial-to-Ethernet converter) that the source connects to."""

    def __init__(self) -> None:
        self.writers: list[asyncio.StreamWriter] = []
        self.received = b""
        self.server: asyncio.Server | None = None

    async def start(self, port: int = 0) -> int:
        self.server = await asyncio.start_server(self._conn, "127.0.0.1", port, reuse_address=True)
        return int(self.server.sockets[0].getsockname()[1])

    async def _conn(self, r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
        self.writers.append(w)
        while data := await r.read(1024):
            self.received += data

    def send(self, data: bytes) -> None:
        for w in self.writers:
            w.write(data)

    async def kill(self) -> None:
        assert self.server is not None
        self.server.close()
        for w in self.writers:
            w.transport.abort()
        self.writers.clear()
        await self.server.wait_closed()


def test_tcp_client_receives_writes_and_reconnects_after_the_server_dies() -> None:
    async def main() -> None:
        dev = DeviceServer()
        port = await dev.start()
        got: list[Received] = []
        src = TcpClientSource("gyro", "compass", got.append, host="127.0.0.1", port=port)
        src.start()
        try:
            await until(lambda: src.state == "up" and len(dev.writers) == 1)
            dev.send(encode_line(hdt(10.0, "HE")))
            await until(lambda: len(got) == 1)
            assert await src.write(b"$HEHDT,11.00,T*00\r\n")
            await until(lambda: dev.received == b"$HEHDT,11.00,T*00\r\n")
            # the peer dies mid-stream (half a sentence sent)
            dev.send(b"$HEHDT,12")
            await asyncio.sleep(0.05)
            await dev.kill()
            await until(lambda: src.state != "up")
            assert src.health()["last_error"]
            await asyncio.sleep(0.7)  # refused connections meanwhile: backoff, no crash
            assert src.state in ("down", "connecting")
            await dev.start(port)
            took = await until(lambda: src.state == "up" and len(dev.writers) == 1, within=2.0)
            assert took < 2.0
            dev.send(encode_line(hdt(13.0, "HE")))
            await until(lambda: len(got) == 2)
        finally:
            await src.stop()
            await dev.kill()
        # the half sentence from before the cut is never glued to the next connection's data
        assert [r.raw_line for r in got] == [hdt(10.0, "HE"), hdt(13.0, "HE")]
        h = src.health()
        assert h["connects"] == 2
        assert h["open_attempts"] >= 3
        assert h["accepted"] == 2 and h["rejected_total"] == 0

    run(main)


def test_tcp_client_refused_costs_no_cpu_and_backs_off() -> None:
    async def main() -> None:
        port = free_port()  # nobody listens
        src = TcpClientSource("gps", "gps", lambda r: None, host="127.0.0.1", port=port)
        src.start()
        try:
            cpu0 = time.process_time()
            await asyncio.sleep(1.5)
            cpu = time.process_time() - cpu0
            h = src.health()
        finally:
            await src.stop()
        # 0.25 s doubling with jitter: at most 5 attempts in 1.5 s, at least 2
        assert 2 <= h["open_attempts"] <= 5, h["open_attempts"]
        assert h["state"] in ("down", "connecting")
        assert "refused" in h["last_error"].lower() or "connect" in h["last_error"].lower()
        assert cpu < 0.2

    run(main)


def test_tcp_client_silent_peer_is_recycled() -> None:
    async def main() -> None:
        dev = DeviceServer()
        port = await dev.start()
        got: list[Received] = []
        src = TcpClientSource(
            "acu", "acu", got.append, host="127.0.0.1", port=port, no_data_timeout_s=0.3
        )
        src.start()
        try:
            await until(lambda: len(dev.writers) == 1)
            dev.send(encode_line(hdt(1.0, "HE")))
            await until(lambda: len(got) == 1)
            # the peer stays connected but says nothing: we hang up and dial again
            await until(lambda: len(dev.writers) == 2, within=2.0)
            assert src.health()["last_error"] == "no data for 0.3 s"
            await until(lambda: src.state == "up")
            dev.writers[-1].write(encode_line(hdt(2.0, "HE")))
            await until(lambda: len(got) == 2)
        finally:
            await src.stop()
            await dev.kill()

    run(main)


def test_tcp_server_frames_each_peer_separately_and_writes_to_all() -> None:
    async def main() -> None:
        got: list[Received] = []
        src = TcpServerSource(
            "acu", "acu", got.append, host="127.0.0.1", port=0, no_data_timeout_s=0.5
        )
        src.start()
        try:
            host, port = await src.wait_listening()
            assert src.state == "connecting"  # listening, nobody connected yet
            r1, w1 = await asyncio.open_connection(host, port)
            r2, w2 = await asyncio.open_connection(host, port)
            await until(lambda: len(src.health()["detail"]["peers"]) == 2)
            assert src.state == "up"
            a, b = encode_line(hdt(100.0, "HE")), encode_line(hdt(200.0, "HE"))
            w1.write(a[:8])
            await w1.drain()
            await asyncio.sleep(0.02)
            w2.write(b[:5])  # interleaved halves: must not mix
            await w2.drain()
            await asyncio.sleep(0.02)
            w1.write(a[8:])
            w2.write(b[5:])
            await until(lambda: len(got) == 2)
            assert sorted(r.raw_line for r in got) == sorted([hdt(100.0, "HE"), hdt(200.0, "HE")])
            assert all(isinstance(r.result, HDT) for r in got)
            back = b"$HEHDT,1.00,T*00\r\n"
            assert await src.write(back)
            assert await r1.readexactly(len(back)) == back
            assert await r2.readexactly(len(back)) == back
            # peer 2 hangs up; peer 1 falls silent and is dropped by the no-data timeout
            w2.close()
            await until(lambda: len(src.health()["detail"]["peers"]) <= 1)
            assert await r1.read() == b""  # we closed it after 0.5 s of silence
            assert "no data for 0.5 s" in src.health()["last_error"]
            await until(lambda: src.state == "connecting")
            # the listener stays: a device connecting again is served at once
            _r3, w3 = await asyncio.open_connection(host, port)
            w3.write(encode_line(hdt(300.0, "HE")))
            await until(lambda: len(got) == 3)
            w3.close()
        finally:
            await src.stop()
        assert await src.write(b"x") is False

    run(main)


def test_tcp_server_refuses_peers_beyond_max_peers() -> None:
    async def main() -> None:
        src = TcpServerSource("c", "compass", lambda r: None, host="127.0.0.1", port=0, max_peers=1)
        src.start()
        try:
            host, port = await src.wait_listening()
            _r1, w1 = await asyncio.open_connection(host, port)
            await until(lambda: len(src.health()["detail"]["peers"]) == 1)
            r2, _w2 = await asyncio.open_connection(host, port)
            assert await asyncio.wait_for(r2.read(), 2) == b""  # closed on us
            assert "refused" in src.health()["last_error"]
            assert len(src.health()["detail"]["peers"]) == 1
            w1.close()
        finally:
            await src.stop()

    run(main)
