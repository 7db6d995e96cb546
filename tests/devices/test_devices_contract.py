"""The contract every device source keeps, whatever its transport, on a device in memory
(app/devices/memory.py): framing and parsing, counts by reason, reconnect and backoff, the no-data
timeout, writes, a failing sink. The transports themselves (pty reads, sockets, hotplug) are tested
on real ptys and sockets in the other files of this folder."""

from __future__ import annotations

import json
import random
import time

from app.devices.acu import PollSource
from app.devices.acu_seatel import FakeDac, SeaTelDac
from app.devices.base import Backoff, Link, Received
from app.devices.memory import MemoryLink, MemorySource, MemoryTransport
from app.nmea.build import encode_line, hdg, hdt
from app.nmea.sentences import HDG, HDT, PSATS, Rejected
from tests.conftest import run, until


def line(h: float) -> bytes:
    return encode_line(hdg(h, 0.0, None, "II"))


def test_lines_split_across_reads_are_framed_parsed_and_counted_by_reason() -> None:
    async def main() -> None:
        link = MemoryLink()
        got: list[Received] = []
        src = MemorySource("compass", "compass", got.append, transport=MemoryTransport([link]))
        src.start()
        try:
            await until(lambda: src.state == "up")
            a = line(101.5)
            link.feed(b"noise" + a[:10])
            assert got == []  # half a sentence is held, not delivered
            link.feed(a[10:] + b"$IIHDG,1.0,,,,*00\r\n" + line(102.0))
            await until(lambda: len(got) == 3)
        finally:
            await src.stop()
        assert [r.raw_line for r in got] == [
            a.decode().strip(),
            "$IIHDG,1.0,,,,*00",
            hdg(102.0, 0.0, None, "II"),
        ]
        first = got[0]
        assert first.role == "compass" and first.source_name == "compass"
        assert isinstance(first.result, HDG) and first.result.heading_deg == 101.5
        assert isinstance(got[1].result, Rejected) and got[1].result.reason == "checksum"
        assert abs(first.t_received - time.time()) < 5
        h = src.health()
        assert json.loads(json.dumps(h)) == h
        assert h["accepted"] == 2
        assert h["rejected"] == {"checksum": 1, "framing.garbage": 1}
        assert h["rejected_total"] == 2
        assert h["bytes_in"] == len(b"noise") + 2 * len(a) + len(b"$IIHDG,1.0,,,,*00\r\n")
        assert h["state"] == "stopped" and h["last_sentence_t"] is not None

    run(main)


def test_each_stream_of_a_link_is_framed_on_its_own() -> None:
    """Two peers of one TCP server interleave their bytes: neither corrupts the other's line."""

    async def main() -> None:
        link = MemoryLink(key="peer-a")
        got: list[Received] = []
        src = MemorySource("gyro", "compass", got.append, transport=MemoryTransport([link]))
        src.start()
        try:
            await until(lambda: src.state == "up")
            a, b = encode_line(hdt(1.0, "HE")), encode_line(hdt(2.0, "HE"))
            link.feed(a[:7])
            link.feed(b, key="peer-b")
            link.feed(a[7:])
            await until(lambda: len(got) == 2)
        finally:
            await src.stop()
        assert [(r.raw_line, type(r.result)) for r in got] == [
            (b.decode().strip(), HDT),
            (a.decode().strip(), HDT),
        ]
        assert src.health()["rejected_total"] == 0

    run(main)


def test_the_peer_closing_ends_the_session_and_the_source_opens_again() -> None:
    async def main() -> None:
        first, second = MemoryLink(), MemoryLink()
        transport = MemoryTransport([first])
        got: list[Received] = []
        src = MemorySource(
            "compass", "compass", got.append, transport=transport, backoff=Backoff(0.02, 0.05)
        )
        src.start()
        try:
            await until(lambda: src.state == "up")
            first.feed(line(1.0))
            first.hang_up()
            await until(lambda: src.state != "up")
            assert src.health()["last_error"] == "closed by peer"
            transport.add(second)
            await until(lambda: src.state == "up")
            second.feed(line(2.0))
            await until(lambda: len(got) == 2)
            h = src.health()
        finally:
            await src.stop()
        assert h["connects"] == 2 and first.closed and second.closed
        assert [r.result.heading_deg for r in got] == [1.0, 2.0]  # type: ignore[union-attr]

    run(main)


def test_a_link_that_fails_names_the_error_and_is_opened_again() -> None:
    async def main() -> None:
        first, second = MemoryLink(), MemoryLink()
        src = MemorySource(
            "compass",
            "compass",
            lambda r: None,
            transport=MemoryTransport([first, second]),
            backoff=Backoff(0.02, 0.05),
        )
        src.start()
        try:
            await until(lambda: src.state == "up")
            first.hang_up(OSError("device reports readiness to read but returned no data"))
            await until(lambda: src.health()["connects"] == 2)
            assert src.health()["last_error"] == (
                "device reports readiness to read but returned no data"
            )
        finally:
            await src.stop()

    run(main)


def test_failed_opens_back_off_and_only_a_session_with_data_resets_the_backoff() -> None:
    """A device that keeps accepting the connection and sending nothing is not hammered."""

    async def main() -> None:
        talking, mute = MemoryLink(), MemoryLink()
        transport = MemoryTransport([OSError("refused"), OSError("refused"), talking])
        backoff = Backoff(initial_s=0.01, cap_s=0.04, rng=random.Random(7))
        src = MemorySource(
            "compass", "compass", lambda r: None, transport=transport, backoff=backoff
        )
        src.start()
        try:
            await until(lambda: src.state == "up")
            h = src.health()
            assert h["open_attempts"] == 3 and h["connects"] == 1
            assert backoff.attempt == 2  # two failed opens, two waits
            talking.feed(line(3.0))
            talking.hang_up()
            await until(lambda: transport.attempts == 4)
            assert backoff.attempt == 1  # the session delivered: reset, then one wait
            transport.add(mute)
            await until(lambda: src.state == "up")
            mute.hang_up()  # nothing delivered: the backoff goes on growing
            await until(lambda: transport.attempts == 5)
            assert backoff.attempt == 2
        finally:
            await src.stop()

    run(main)


def test_a_silent_link_is_closed_after_the_no_data_timeout_and_opened_again_at_once() -> None:
    """A silent handle may be stale while the device is fine: no backoff wait before reopening."""

    async def main() -> None:
        silent, fresh = MemoryLink(), MemoryLink()
        got: list[Received] = []
        src = MemorySource(
            "compass",
            "compass",
            got.append,
            transport=MemoryTransport([silent, fresh]),
            no_data_timeout_s=0.2,
            backoff=Backoff(initial_s=20.0, cap_s=20.0),  # a backoff wait would fail the test
        )
        src.start()
        try:
            await until(lambda: src.state == "up")
            silent.feed(line(5.0))
            await until(lambda: src.health()["connects"] == 2)
            assert silent.closed and src.health()["last_error"] == "no data for 0.2 s"
            fresh.feed(line(6.0))
            await until(lambda: len(got) == 2)
        finally:
            await src.stop()

    run(main)


def test_writes_reach_the_device_and_a_write_while_down_is_a_counted_drop() -> None:
    async def main() -> None:
        link = MemoryLink()
        transport = MemoryTransport()
        src = MemorySource("acu", "acu", lambda r: None, transport=transport)
        src.start()
        try:
            out = encode_line(hdt(123.4, "HE"))
            await until(lambda: transport.attempts == 1)
            assert await src.write(out) is False  # no link yet
            transport.add(link)
            await until(lambda: src.state == "up")
            assert await src.write_heading(123.4, out) is True
            assert link.written == [out]
            link.hang_up()
            await until(lambda: src.state != "up")
            assert await src.write(out) is False
            h = src.health()
        finally:
            await src.stop()
        assert h["writes_dropped"] == 2 and h["bytes_out"] == len(out)

    run(main)


def test_a_failing_sink_is_counted_and_the_source_carries_on() -> None:
    async def main() -> None:
        link = MemoryLink()
        got: list[Received] = []

        def sink(r: Received) -> None:
            got.append(r)
            if len(got) == 1:
                raise RuntimeError("runtime bug")

        src = MemorySource("gyro", "compass", sink, transport=MemoryTransport([link]))
        src.start()
        try:
            await until(lambda: src.state == "up")
            link.feed(encode_line(hdt(1.0, "HE")) + encode_line(hdt(2.0, "HE")))
            await until(lambda: len(got) == 2)
            h = src.health()
        finally:
            await src.stop()
        assert h["sink_errors"] == 1 and h["state"] == "up" and h["connects"] == 1

    run(main)


class MemoryPollSource(PollSource):
    """A poll-based ACU source (its own session: polls, replies) over memory links."""

    def __init__(self, transport: MemoryTransport, **kw: object) -> None:
        super().__init__(host="memory", port=0, **kw)  # type: ignore[arg-type]
        self.transport = transport

    async def _open(self) -> Link:
        return await self.transport.open()


def test_a_poll_source_whose_acu_stops_answering_is_recycled_and_recovers() -> None:
    async def main() -> None:
        fake = FakeDac()
        silent = False

        def dac(data: bytes) -> bytes | None:
            return None if silent else fake.respond(data)

        transport = MemoryTransport(factory=lambda: MemoryLink(reply=dac))  # takes every connection
        got: list[Received] = []
        src = MemoryPollSource(
            transport,
            name="acu",
            role="acu",
            sink=got.append,
            protocol=SeaTelDac(lock_threshold=100),
            poll_hz=10,
            reply_timeout_s=0.05,
            no_data_timeout_s=0.3,
        )
        src.start()
        try:
            await until(lambda: len(got) >= 1)
            assert isinstance(got[0].result, PSATS) and got[0].result.tracking_locked
            silent = True  # the DAC hangs: connected, but it stops answering
            await until(lambda: len(transport.opened) >= 2, within=2)
            assert src.health()["last_error"] == "no data for 0.3 s"
            silent = False
            n = len(got)
            await until(lambda: len(got) > n, within=2)
        finally:
            await src.stop()
        polls = b"".join(transport.opened[0].written)  # type: ignore[attr-defined]
        assert polls.startswith(b"%PH%PH")  # the protocol's requests, one at a time

    run(main)
