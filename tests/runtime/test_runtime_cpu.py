"""What the runtime no longer spends CPU on, and that nothing a consumer or a client sees
changed with it: no hub event is built for a compass sample no client takes, outputs are ticked
by a timer when something is due instead of a 20 ms poll, a stream event is serialised once for
every client, ``serve`` writes no access log, and a framed line becomes its ``Received`` without
the frozen dataclass's slow ``__init__``. (The CPU figures themselves are in bench/footprint.)"""

from __future__ import annotations

import asyncio
import dataclasses
import itertools
import json
import random
import socket
from pathlib import Path

import httpx
import pynmea2
import pytest

from app.broadcast import Hub, encoded, ws_text
from app.config import Config
from app.devices.base import Received, _received
from app.nmea.build import encode_line, hdt
from app.nmea.parse import parse
from app.outputs import CallbackTransport, Output
from app.runtime import OUTPUT_TIMER_SLACK_S, Runtime
from tests import pynmea2_ths  # noqa: F401  (teaches pynmea2 THS)
from tests.serving import serve

# ------------------------------------------------------------------------------ the runtime


def _config(compass_port: int, udp_port: int, rate_hz: float) -> Config:
    return Config.model_validate(
        {
            "sources": [
                {"name": "compass", "role": "compass", "kind": "tcp", "host": "127.0.0.1",
                 "port": compass_port, "no_data_timeout_s": 0},
            ],
            "outputs": [
                {"name": "fc", "kind": "udp", "host": "127.0.0.1", "port": udp_port,
                 "talker": "IN", "rate_hz": rate_hz},
            ],
        }
    )  # fmt: skip


def test_headings_reach_the_consumer_and_only_stream_clients_that_take_them(
    tmp_path: Path,
) -> None:
    """A 50 Hz compass into a 10 Hz output: the consumer gets the rate, and the last heading
    (held by the rate cap) goes out by the output's own timer; no heading event is published
    while no client takes headings; a client that does gets the latest heading."""

    async def scenario() -> None:
        rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rx.bind(("127.0.0.1", 0))
        rx.setblocking(False)
        peers: list[asyncio.StreamWriter] = []

        async def on_peer(_r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
            peers.append(w)

        server = await asyncio.start_server(on_peer, "127.0.0.1", 0)
        rt = Runtime(
            _config(server.sockets[0].getsockname()[1], rx.getsockname()[1], 10.0),
            db_path=str(tmp_path / "rt.db"),
            env={"SATCOMPASS_ADMIN_PASSWORD": "runtime-cpu-test-pw"},
        )
        await rt.start()
        loop = asyncio.get_running_loop()

        def drain() -> list[pynmea2.NMEASentence]:
            out: list[pynmea2.NMEASentence] = []
            while True:
                try:
                    data = rx.recv(4096)
                except BlockingIOError:
                    return out
                out += [pynmea2.parse(x, check=True) for x in data.decode().split("\r\n")[:-1]]

        async def compass(first: float, n: int) -> list[pynmea2.NMEASentence]:
            got: list[pynmea2.NMEASentence] = []
            for i in range(n):  # 50 Hz
                peers[0].write(encode_line(hdt(first + i * 0.1, talker="HE")))
                await asyncio.sleep(0.02)
                got += drain()
            return got

        try:
            for _ in range(100):
                if peers:
                    break
                await asyncio.sleep(0.02)
            assert peers, "the compass source did not connect"
            published = rt.hub.published
            t0 = loop.time()
            during = await compass(100.0, 50)  # 1 s
            await asyncio.sleep(0.3)  # the held last heading goes out within a period or so
            during += drain()
            elapsed = loop.time() - t0
            hdts = [float(s.heading) for s in during if s.sentence_type == "HDT"]
            # the rate cap (10 Hz, a burst of 2) holds, and the consumer is not starved
            assert 5 <= len(hdts) <= 10 * elapsed + 3, hdts
            assert hdts[-1] == 104.9, hdts  # the last compass sample, sent after being held
            assert rt.hub.published == published  # no heading event: nobody takes them

            async with rt.subscribe(["alarm"]):
                await compass(110.0, 10)
                assert rt.hub.published == published  # an alarm client takes no headings
            async with rt.subscribe(["heading"]) as sub:
                first = await sub.next(within_s=1.0)  # the current heading, on subscribing
                assert first is not None and first[0] == "heading"
                await compass(120.0, 10)
                assert rt.hub.published >= published + 10  # one per compass sample now
                latest = await sub.next(within_s=1.0)
                assert latest is not None and latest[0] == "heading"
                assert latest[1]["heading_deg"] == pytest.approx(120.9)
        finally:
            await rt.stop()
            server.close()
            rx.close()

    asyncio.run(scenario())


def test_a_silent_compass_is_repeated_as_no_heading_at_the_output_rate(tmp_path: Path) -> None:
    """Before any compass sample the consumer hears THS V, repeated at its rate (by the
    output's timer), never faster."""

    async def scenario() -> None:
        rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rx.bind(("127.0.0.1", 0))
        rx.setblocking(False)
        server = await asyncio.start_server(lambda r, w: None, "127.0.0.1", 0)
        rt = Runtime(
            _config(server.sockets[0].getsockname()[1], rx.getsockname()[1], 5.0),
            db_path=str(tmp_path / "rt.db"),
            env={"SATCOMPASS_ADMIN_PASSWORD": "runtime-cpu-test-pw"},
        )
        await rt.start()
        loop = asyncio.get_running_loop()
        try:
            got: list[pynmea2.NMEASentence] = []
            t0 = loop.time()
            while loop.time() - t0 < 2.0:
                await asyncio.sleep(0.05)
                while True:
                    try:
                        data = rx.recv(4096)
                    except BlockingIOError:
                        break
                    got += [pynmea2.parse(x, check=True) for x in data.decode().split("\r\n")[:-1]]
            elapsed = loop.time() - t0
            ths = [s for s in got if s.sentence_type == "THS"]
            assert ths and all(s.data[1] == "V" for s in ths)
            assert not [s for s in got if s.sentence_type == "HDT"]
            assert 4 <= len(ths) <= 5 * elapsed + 2, len(ths)  # at the rate (5 Hz), no faster
        finally:
            await rt.stop()
            server.close()
            rx.close()

    asyncio.run(scenario())


# ------------------------------------------------------------------------------ the output's timer


def _drive(rate_hz: float, offers_s: list[float], seconds: float) -> tuple[list[float], int]:
    """Drive an Output as the runtime does now: ``offer_heading`` per compass sample, ``tick``
    when a timer armed from ``next_tick_in`` (plus the runtime's slack) fires, re-armed after
    each tick and sooner when an offer is held. Before every step, probe: wherever
    ``next_tick_in`` says nothing is due, a ``tick`` must send nothing. Returns per offered
    heading the delay to its first send (inf when never sent) and how many ticks were made."""
    now = [0.0]
    sent: list[tuple[float, bytes]] = []
    out = Output(
        "radar",
        CallbackTransport("capture", lambda data: sent.append((now[0], data))),
        sentences=["HDT"],
        rate_hz=rate_hz,
        clock=lambda: now[0],
    )

    def arm() -> float:
        return now[0] + out.next_tick_in() + OUTPUT_TIMER_SLACK_S

    def probe(t: float) -> None:
        now[0] = t
        if out.next_tick_in() > 1e-9:
            n = len(sent)
            out.tick()
            assert len(sent) == n, f"a tick at {t:.6f} s sent although nothing was due"

    timer_at = arm()
    ticks = 0
    offered: dict[str, float] = {}
    j = 0
    rng = random.Random(7)
    while True:
        t_offer = offers_s[j] if j < len(offers_s) else seconds
        t_next = min(t_offer, timer_at)
        if t_next >= seconds:
            break
        probe(now[0] + rng.random() * (t_next - now[0]))
        if t_offer <= timer_at:
            now[0] = t_offer
            heading = 10.0 + 0.01 * j
            offered[f"{heading:.2f}"] = t_offer
            if out.offer_heading(heading, "A"):
                timer_at = min(timer_at, arm())
            j += 1
        else:
            now[0] = timer_at
            out.tick()
            ticks += 1
            timer_at = arm()
    first: dict[str, float] = {}
    for t, data in sent:
        key = data.decode().split(",")[1]
        first.setdefault(key, t)
    delays = [first[k] - t if k in first else float("inf") for k, t in offered.items()]
    return delays, ticks


def _compass(period_s: float, jitter_s: float, seconds: float, seed: int = 1) -> list[float]:
    rng = random.Random(seed)
    n = int(seconds / period_s)
    return sorted(0.007 + k * period_s + rng.random() * jitter_s for k in range(n))


def test_a_10hz_compass_into_a_10hz_output_goes_out_at_once_every_time() -> None:
    delays, ticks = _drive(10.0, _compass(0.1, 0.001, 60.0), 60.0)
    assert max(delays) == 0.0  # no heading held back, none lost
    assert ticks <= len(delays) + 2  # the timer looks about once per heading, not 50 times a second


def test_a_held_heading_goes_out_when_the_budget_allows_not_a_poll_later() -> None:
    # a 50 Hz compass into a 10 Hz output: most are replaced before their turn (the cap), and
    # the ones sent are sent within a millisecond of their turn
    offers = _compass(0.02, 0.0005, 20.0)
    delays, _ = _drive(10.0, offers, 20.0)
    sent = [d for d in delays if d != float("inf")]
    assert 10.0 * 20.0 * 0.9 <= len(sent) <= 10.0 * 20.0 / 0.9 + 2  # the rate, with the slack
    # each within the slack of its turn: never later than the next sample would replace it
    assert max(sent) <= 0.02 + OUTPUT_TIMER_SLACK_S


def test_a_late_sentence_does_not_hold_the_following_ones() -> None:
    offers = _compass(0.1, 0.001, 30.0)
    offers[100] += 0.06  # one 60 ms stall
    offers.sort()
    delays, _ = _drive(10.0, offers, 30.0)
    assert sum(1 for d in delays if d > 0.005) <= 1
    assert float("inf") not in delays


def test_repeats_come_at_the_rate_when_the_compass_stops() -> None:
    now = [0.0]
    sent: list[float] = []
    out = Output("radar", CallbackTransport("c", lambda d: sent.append(now[0])),
                 sentences=["THS"], rate_hz=10.0, clock=lambda: now[0])  # fmt: skip
    out.offer_heading(123.0, "A")
    ticks = 0
    while now[0] < 3.0:  # tick when due, as the runtime's timer does
        now[0] += out.next_tick_in()
        out.tick()
        ticks += 1
    gaps = [b - a for a, b in itertools.pairwise(sent)]
    assert gaps[0] == pytest.approx(0.15)  # the first repeat after 1.5 periods of silence
    assert all(g == pytest.approx(0.1) for g in gaps[1:])  # then one per period
    assert ticks == len(sent) - 1  # and every tick at next_tick_in sent one


# ------------------------------------------------------------------------------ the hub


def test_every_client_gets_one_object_serialised_once_as_json_dumps_would() -> None:
    async def scenario() -> None:
        hub = Hub()
        assert not hub.wants("heading")  # nobody subscribed
        a = hub.subscribe()
        b = hub.subscribe(["alarm"])
        assert hub.wants("heading") and hub.wants("alarm")
        a.close()
        assert not hub.wants("heading") and hub.wants("alarm")
        a, c = hub.subscribe(), hub.subscribe()
        data = {"heading_deg": 123.4, "mode": "A", "position": {"lat": 36.0, "lon": None}}
        hub.publish("heading", data)
        _, got_a = await a.__anext__()
        _, got_c = await c.__anext__()
        assert got_a is got_c and got_a == data and isinstance(got_a, dict)
        text = encoded(got_a)
        assert text == json.dumps(data, separators=(",", ":"))
        assert encoded(got_c) is text  # made once, whatever the number of clients
        assert encoded(got_a, compact=False) == json.dumps(data)
        assert ws_text("heading", got_a) == json.dumps({"event": "heading", "data": data})
        plain = {"état": "ok", "n": [1, 2.5, None]}  # not published: serialised afresh
        assert encoded(plain) == json.dumps(plain, separators=(",", ":"))
        assert ws_text("status", plain) == json.dumps({"event": "status", "data": plain})
        for s in (a, b, c):
            s.close()

    asyncio.run(scenario())


# ------------------------------------------------------------------------------ the source


def test_a_received_line_is_exactly_a_received() -> None:
    line = "$HEHDT,123.4,T*2D"
    args = (1.5, "compass", "compass-tcp", line, parse(line))
    fast, slow = _received(*args), Received(*args)  # type: ignore[arg-type]
    assert type(fast) is Received
    assert fast == slow and hash(fast) == hash(slow) and repr(fast) == repr(slow)
    assert dataclasses.astuple(fast) == dataclasses.astuple(slow)
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.role = "gps"  # type: ignore[misc]


# ------------------------------------------------------------------------------ serve


def test_serve_logs_no_line_per_request(tmp_path: Path) -> None:
    with serve(tmp_path) as server:
        for _ in range(3):
            assert httpx.get(server.base + "/api/v1/healthz").status_code == 200
        assert httpx.get(server.base + "/api/v1/no-such-route").status_code == 404
        log = server.log_tail(100_000)
    assert "Uvicorn running" in log or "Application startup complete" in log  # still logging
    assert "/api/v1/healthz" not in log and "/api/v1/no-such-route" not in log
