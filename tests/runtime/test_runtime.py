"""The runtime in-process with real sockets: a compass on TCP, a consumer on UDP, a real SQLite
file. What fire control receives when the compass goes silent, and that a failing consumer or
store never stops the heading."""

from __future__ import annotations

import asyncio
import socket
from pathlib import Path

import pynmea2

from app.config import Config
from app.nmea.build import encode_line, hdt
from app.runtime import Runtime
from tests import pynmea2_ths  # noqa: F401  (teaches pynmea2 THS)


def config(compass_port: int, udp_port: int) -> Config:
    return Config.model_validate(
        {
            "sources": [
                {"name": "compass", "role": "compass", "kind": "tcp", "host": "127.0.0.1",
                 "port": compass_port, "no_data_timeout_s": 0},
            ],
            "outputs": [
                {"name": "fc", "kind": "udp", "host": "127.0.0.1", "port": udp_port,
                 "talker": "IN"},
            ],
        }
    )  # fmt: skip


def test_silent_compass_becomes_v_at_the_consumer_within_the_timeout(tmp_path: Path) -> None:
    async def scenario() -> None:
        rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rx.bind(("127.0.0.1", 0))
        rx.setblocking(False)
        peers: list[asyncio.StreamWriter] = []

        async def on_peer(_r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
            peers.append(w)

        server = await asyncio.start_server(on_peer, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        rt = Runtime(
            config(port, rx.getsockname()[1]),
            db_path=str(tmp_path / "rt.db"),
            env={"SATCOMPASS_ADMIN_PASSWORD": "runtime-test-pw"},
        )
        await rt.start()
        loop = asyncio.get_running_loop()
        try:
            for _ in range(100):
                if peers:
                    break
                await asyncio.sleep(0.02)

            def drain() -> list[pynmea2.NMEASentence]:
                out = []
                while True:
                    try:
                        data = rx.recv(4096)
                    except BlockingIOError:
                        return out
                    out += [pynmea2.parse(x, check=True) for x in data.decode().split("\r\n")[:-1]]

            drain()  # before the compass speaks the consumer hears "no heading" (THS V)
            during: list[pynmea2.NMEASentence] = []
            for i in range(20):  # 2 s of a 10 Hz compass
                peers[0].write(encode_line(hdt(100.0 + i * 0.1, talker="HE")))
                await asyncio.sleep(0.1)
                during += drain()
            hdts = [s for s in during if s.sentence_type == "HDT"]
            assert len(hdts) >= 15 and float(hdts[-1].heading) == 101.9
            assert not [s for s in during if s.sentence_type == "THS" and s.data[1] == "V"][2:]
            got: list[pynmea2.NMEASentence] = []
            silent_at = loop.time()
            v_at = None
            while loop.time() - silent_at < 5.0 and v_at is None:
                try:
                    data = rx.recv(4096)
                except BlockingIOError:
                    await asyncio.sleep(0.01)
                    continue
                for line in data.decode().split("\r\n")[:-1]:
                    s = pynmea2.parse(line, check=True)
                    got.append(s)
                    if s.sentence_type == "THS" and s.data[1] == "V":
                        v_at = loop.time()
            assert v_at is not None, "the consumer never heard that the heading is gone"
            # the engine's compass timeout (2 s) plus its 1 s tick, at most
            assert v_at - silent_at < 3.5
            assert rt.heading()["mode"] == "V" and rt.heading()["heading_deg"] is None
        finally:
            await rt.stop()
            server.close()
            rx.close()

    asyncio.run(scenario())
