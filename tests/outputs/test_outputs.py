"""NMEA outputs: consumers on real UDP sockets, a real TCP server and a real pseudo-terminal
receive valid HDT/THS (checked with the independent parser pynmea2)."""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import socket
import tty

import pynmea2
import pytest

from app.outputs import Output, SerialTransport, TcpServerTransport, UdpTransport
from tests import pynmea2_ths  # noqa: F401  (teaches pynmea2 THS)


class FakeClock:
    """Injected time for the rate logic (the sockets themselves are real)."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def parse_all(data: bytes) -> list[pynmea2.NMEASentence]:
    lines = data.decode("ascii").split("\r\n")
    assert lines[-1] == ""
    return [pynmea2.parse(line, check=True) for line in lines[:-1]]


def udp_listener() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(2.0)
    return s


def test_udp_consumer_gets_hdt_and_ths_with_mode() -> None:
    async def scenario() -> None:
        rx = udp_listener()
        clock = FakeClock()
        out = Output(
            "radar", UdpTransport("127.0.0.1", rx.getsockname()[1]), talker="IN", clock=clock
        )
        await out.transport.start()
        out.offer_heading(201.34, "A")
        hdt, ths = parse_all(rx.recv(2048))
        assert hdt.sentence_type == "HDT" and hdt.talker == "IN"
        assert float(hdt.heading) == pytest.approx(201.34, abs=0.005)
        assert ths.sentence_type == "THS" and ths.data[1] == "A"
        assert float(ths.data[0]) == pytest.approx(201.34, abs=0.005)
        # stale correction goes out as E, never A
        clock.now += 0.1
        out.offer_heading(201.30, "E")
        _, ths = parse_all(rx.recv(2048))
        assert ths.data[1] == "E"
        # no valid heading: THS with an empty heading and V, and no HDT at all
        clock.now += 0.1
        out.offer_heading(None, "V")
        (only,) = parse_all(rx.recv(2048))
        assert only.sentence_type == "THS" and only.data == ["", "V"]
        assert out.health_dict()["last_mode"] == "V"
        await out.transport.stop()
        rx.close()

    asyncio.run(scenario())


def test_rate_cap_and_steady_repeat() -> None:
    async def scenario() -> None:
        rx = udp_listener()
        rx.settimeout(0.2)
        clock = FakeClock()
        out = Output(
            "fc", UdpTransport("127.0.0.1", rx.getsockname()[1]), rate_hz=2.0, clock=clock,
            sentences=["THS"],
        )  # fmt: skip
        await out.transport.start()
        # a burst of two goes out at once (one late sentence must not delay the next) ...
        out.offer_heading(10.0, "A")
        clock.now += 0.05
        out.offer_heading(10.5, "A")
        assert [float(parse_all(rx.recv(2048))[0].data[0]) for _ in range(2)] == [10.0, 10.5]
        clock.now += 0.05
        out.offer_heading(11.0, "A")  # ... a third within the period is held
        out.tick()
        with pytest.raises(TimeoutError):
            rx.recv(2048)
        clock.now += 0.4  # a token is back (0.9 period, 10 % slack): the held value goes out
        out.tick()
        (ths,) = parse_all(rx.recv(2048))
        assert float(ths.data[0]) == pytest.approx(11.0)
        # over a long run the cap holds: a 20 Hz compass into a 2 Hz output gets ~2.2 Hz
        sent = 0
        for _ in range(200):  # 10 s
            clock.now += 0.05
            out.offer_heading(12.0, "A")
            out.tick()
            with contextlib.suppress(TimeoutError):
                while True:
                    rx.settimeout(0.001)
                    rx.recv(2048)
                    sent += 1
        clock.now += 0.45  # let the last held heading out
        out.tick()
        with contextlib.suppress(TimeoutError):
            while True:
                rx.recv(2048)
                sent += 1
        rx.settimeout(0.2)
        assert 20 <= sent <= 2 + 10.5 * 2.0 / 0.9 + 1
        clock.now += 0.5  # one period without news: not yet repeated (the compass may be late)
        out.tick()
        with pytest.raises(TimeoutError):
            rx.recv(2048)
        clock.now += 0.25  # 1.5 periods without news: the latest is repeated
        out.tick()
        (ths,) = parse_all(rx.recv(2048))
        assert float(ths.data[0]) == pytest.approx(12.0) and ths.data[1] == "A"
        clock.now += 1.5  # past max_age_s (2 s) since the heading came: repeated as not valid
        out.tick()
        (ths,) = parse_all(rx.recv(2048))
        assert ths.data == ["", "V"]
        await out.transport.stop()
        rx.close()

    asyncio.run(scenario())


def test_gps_pass_through_only_to_consumers_that_want_it() -> None:
    async def scenario() -> None:
        rx1, rx2 = udp_listener(), udp_listener()
        rx2.settimeout(0.2)
        a = Output("acu", UdpTransport("127.0.0.1", rx1.getsockname()[1]), passthrough=["GGA"])
        b = Output("radar", UdpTransport("127.0.0.1", rx2.getsockname()[1]))
        for o in (a, b):
            await o.transport.start()
        gga = "$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47"
        for o in (a, b):
            o.offer_sentence("GGA", gga)
        assert rx1.recv(2048) == (gga + "\r\n").encode()
        with pytest.raises(TimeoutError):
            rx2.recv(2048)
        for o in (a, b):
            await o.transport.stop()

    asyncio.run(scenario())


def test_bad_output_settings_name_the_key() -> None:
    t = UdpTransport("127.0.0.1", 9)
    with pytest.raises(ValueError, match=r"outputs\.x\.sentences"):
        Output("x", t, sentences=["HDG"])
    with pytest.raises(ValueError, match=r"outputs\.x\.talker"):
        Output("x", t, talker="in")
    with pytest.raises(ValueError, match=r"outputs\.x\.rate_hz"):
        Output("x", t, rate_hz=0.0)
    with pytest.raises(ValueError, match=r"outputs\.x\.passthrough"):
        Output("x", t, passthrough=["HDT"])


def test_tcp_server_serves_clients_and_drops_a_stuck_one() -> None:
    async def scenario() -> None:
        transport = TcpServerTransport("127.0.0.1", 0)
        clock = FakeClock()
        out = Output("fc", transport, clock=clock)
        await transport.start()
        reader, writer = await asyncio.open_connection("127.0.0.1", transport.port)
        # a client that never reads, with a tiny receive buffer
        stuck = socket.socket()
        stuck.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1024)
        stuck.connect(("127.0.0.1", transport.port))
        for _ in range(100):
            if transport.health()["clients"] == 2:
                break
            await asyncio.sleep(0.01)
        assert transport.health()["clients"] == 2
        received = b""
        for i in range(40_000):  # at most ~2 MB; loopback buffers hold a few hundred kB
            if transport.health()["disconnected_slow"] and i > 1000:
                break
            clock.now += 0.1
            out.offer_heading(float(i % 360), "A")
            if i % 50 == 0:
                await asyncio.sleep(0)  # let the event loop flush, as in the runtime
                while True:
                    try:
                        received += await asyncio.wait_for(reader.read(65536), 0.01)
                    except TimeoutError:
                        break
        assert transport.health()["disconnected_slow"] == 1
        assert transport.health()["clients"] == 1
        sentences = parse_all(received[: received.rfind(b"\r\n") + 2])
        assert len(sentences) > 1000 and {s.sentence_type for s in sentences} == {"HDT", "THS"}
        writer.close()
        stuck.close()
        await transport.stop()

    asyncio.run(scenario())


def test_serial_consumer_on_a_pty_gets_valid_sentences() -> None:
    async def scenario() -> None:
        master, slave = os.openpty()
        tty.setraw(master)
        transport = SerialTransport(os.ttyname(slave), baudrate=4800)
        out = Output("acu", transport, talker="HE")
        await transport.start()
        for _ in range(200):
            if transport.state == "up":
                break
            await asyncio.sleep(0.01)
        assert transport.state == "up"
        out.offer_heading(123.45, "A")
        loop = asyncio.get_running_loop()
        data = b""
        while data.count(b"\r\n") < 2:
            data += await asyncio.wait_for(loop.run_in_executor(None, os.read, master, 1024), 2)
        hdt, ths = parse_all(data)
        assert hdt.talker == "HE" and float(hdt.heading) == pytest.approx(123.45, abs=0.005)
        assert ths.data[1] == "A"
        await transport.stop()
        os.close(master)
        os.close(slave)

    asyncio.run(scenario())


def test_one_decimal_for_consumers_that_want_it() -> None:
    async def scenario() -> None:
        rx = udp_listener()
        out = Output("old-radar", UdpTransport("127.0.0.1", rx.getsockname()[1]), decimals=1)
        await out.transport.start()
        out.offer_heading(201.34, "A")
        hdt, ths = parse_all(rx.recv(2048))
        assert hdt.data[0] == "201.3" and ths.data == ["201.3", "A"]
        await out.transport.stop()
        rx.close()

    asyncio.run(scenario())


def test_a_repeated_heading_is_sent_as_built_for_each_consumer_and_a_bad_one_is_not_kept() -> None:
    from app.nmea import build
    from app.outputs import CallbackTransport

    sent: dict[str, list[bytes]] = {"radar": [], "acu": []}
    clock = FakeClock()
    radar = Output("radar", CallbackTransport("r", sent["radar"].append), talker="IN", clock=clock)
    acu = Output(
        "acu", CallbackTransport("a", sent["acu"].append), talker="HE", decimals=1, clock=clock
    )
    for value, mode in [(201.34, "A"), (201.34, "A"), (201.34, "E"), (None, "V"), (201.34, "A")]:
        clock.now += 0.2
        for out in (radar, acu):
            out.offer_heading(value, mode)
    for out, got in ((radar, sent["radar"]), (acu, sent["acu"])):
        expect = []
        for value, mode in [(201.34, "A"), (201.34, "A"), (201.34, "E"), (None, "V")]:
            lines = [] if value is None else [build.hdt(value, out.talker, decimals=out.decimals)]
            lines.append(build.ths(value, mode, out.talker, decimals=out.decimals))
            expect.append("".join(f"{x}\r\n" for x in lines).encode())
        assert got == [*expect, expect[0]]
    assert sent["acu"][0] == b"$HEHDT,201.3,T*2F\r\n$HETHS,201.3,A*2D\r\n"
    # a value that cannot go out raises every time it is offered (it is never remembered)
    for _ in range(2):
        clock.now += 0.2
        with pytest.raises(ValueError):
            radar.offer_heading(math.nan, "A")
    clock.now += 0.2
    radar.offer_heading(201.34, "A")
    assert sent["radar"][-1] == sent["radar"][0]
