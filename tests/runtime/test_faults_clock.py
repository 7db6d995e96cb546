"""Clock jumps. The runtime stamps every received line with the wall clock (``time.time()``), and
the engine does all its timing on those stamps, so a step of the system clock (NTP stepping
after boot, an RTC set wrong, an operator fixing the date) is a jump in the engine's time.

What must hold, whatever the clock does: nothing raises, every compass sentence still gives a
heading, no age is negative, the procedure does not make a result out of a window whose time
went backwards out of wrong samples (its value stays right), and a compass that goes silent is
no heading within the timeout.

Part of it runs the engine alone on a generated log (``tests/loggen.py``) whose times are
stepped; part runs a real :class:`app.runtime.Runtime` (real SQLite file) with an injected clock
and its sources' sink, exactly as a device source calls it.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import socket
from pathlib import Path

from app.config import Config
from app.devices import Received
from app.engine import (
    CorrectionApplied,
    CorrectionConfirmed,
    CorrectionProposed,
    Engine,
    HeadingOutput,
)
from app.nmea import GGA, PSATS, RMC, parse
from app.nmea.build import gga, hdt, psats, rmc
from app.runtime import Runtime
from tests.loggen import Deployment, Scenario, generate

T0 = 1_796_083_200.0  # 2026-12-01T00:00:00Z


def _log() -> list[tuple[float, str, object]]:
    deps = [Deployment(38.2, 128.6, heading_deg=70.0, duration_s=120.0)]
    log = generate(Scenario(deps, deviation=lambda h: 2.0, seed=7))
    return [(t, ch, v) for t, ch, v in log.records if v is not None]


def _replay(records: list[tuple[float, str, object]], step_at: float, step_s: float) -> list:  # type: ignore[type-arg]
    engine = Engine()
    events = []
    compass = 0
    headings = 0
    for t, ch, v in records:
        tt = t + (step_s if t >= step_at else 0.0)
        out = engine.feed(tt, ch, v)  # type: ignore[arg-type]
        if ch == "compass":
            compass += 1
            hs = [e for e in out if isinstance(e, HeadingOutput)]
            headings += len(hs)
            for h in hs:
                assert h.heading_deg is None or (
                    math.isfinite(h.heading_deg) and 0.0 <= h.heading_deg < 360.0
                )
        events += out
        events += engine.tick(tt)
    assert headings == compass, "every compass sentence gives a heading, clock or no clock"
    return events


def _results(events: list) -> list:  # type: ignore[type-arg]
    return [
        e for e in events if isinstance(e, CorrectionProposed | CorrectionApplied |
                                        CorrectionConfirmed)
    ]  # fmt: skip


def test_the_clock_stepping_back_or_ahead_mid_procedure_breaks_nothing() -> None:
    records = _log()
    base = _results(_replay(records, math.inf, 0.0))
    assert base, "the log calibrates when the clock is steady"
    t_first = base[0].t
    for step in (-3600.0, -0.5, +0.5, +86400.0):
        # the step lands in the middle of the procedure: after the first windows
        events = _replay(records, t_first - 7.5, step)
        for e in _results(events):
            # whatever window the step fell in, a correction made is still the right one
            assert math.isfinite(e.value_deg) and abs(e.value_deg - base[0].value_deg) < 0.05


def _runtime(tmp_path: Path, now: list[float], udp_port: int | None = None) -> Runtime:
    outputs = []
    if udp_port is not None:
        outputs = [{"name": "fc", "kind": "udp", "host": "127.0.0.1", "port": udp_port}]
    return Runtime(
        Config.model_validate({"outputs": outputs}),
        db_path=str(tmp_path / "clock.db"),
        env={"SATCOMPASS_ADMIN_PASSWORD": "clock-test-password"},
        clock=lambda: now[0],
    )


def _feed(rt: Runtime, now: list[float], role: str, line: str) -> None:
    rt._on_received(Received(now[0], role, role, line, parse(line)))  # type: ignore[arg-type]


def _lines(i: int) -> list[tuple[str, str]]:
    out = [("compass", hdt(97.5 + 0.01 * (i % 5), "HC"))]
    if i % 10 == 0:
        tod = 3600.0 + i / 10
        out += [
            ("gps", gga(GGA("GP", tod, 37.772, 128.947, 1, 9, 0.9, 15.0, 20.0))),
            ("gps", rmc(RMC("GP", tod, True, 37.772, 128.947, 0.0, None, (2026, 12, 1), None,
                            "A"))),
            ("acu", psats(PSATS(tod, "T", True, "KS5", 113.0, 61.3, None, None, 44.0, 11.0))),
        ]  # fmt: skip
    return out


def _ages_not_negative(rt: Runtime) -> None:
    st = rt.status()
    h = st["heading"]
    assert h["age_s"] is None or h["age_s"] >= 0.0
    if h["position"] is not None:
        assert h["position"]["age_s"] >= 0.0
    if st["acu"] is not None and st["acu"]["age_s"] is not None:
        assert st["acu"]["age_s"] >= 0.0


def test_runtime_ages_stay_non_negative_and_the_heading_goes_on_across_steps(
    tmp_path: Path,
) -> None:
    async def scenario() -> None:
        now = [T0]
        rt = _runtime(tmp_path, now)
        await rt.start()
        try:
            for i in range(50):
                now[0] += 0.1
                for role, line in _lines(i):
                    _feed(rt, now, role, line)
            assert rt.heading()["mode"] in ("A", "E")
            for step in (-3600.0, +86400.0):
                now[0] += step
                _ages_not_negative(rt)
                for i in range(30):
                    now[0] += 0.1
                    for role, line in _lines(i):
                        _feed(rt, now, role, line)
                    _ages_not_negative(rt)
                h = rt.heading()
                assert h["mode"] in ("A", "E") and h["heading_deg"] is not None
                assert abs(h["heading_deg"] - 97.5) < 0.1
            assert rt.status()["engine_errors"] == 0
        finally:
            await rt.stop()

    asyncio.run(asyncio.wait_for(scenario(), 30))


def test_a_compass_silent_after_the_clock_stepped_back_is_no_heading(tmp_path: Path) -> None:
    async def scenario() -> None:
        now = [T0]
        rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        rx.bind(("127.0.0.1", 0))
        rx.setblocking(False)
        rt = _runtime(tmp_path, now, rx.getsockname()[1])
        await rt.start()
        try:
            for _ in range(30):
                now[0] += 0.1
                _feed(rt, now, "compass", hdt(97.5, "HC"))
            assert rt.heading()["heading_deg"] == 97.5
            # the clock steps back an hour and the compass falls silent at the same moment
            now[0] -= 3600.0
            for _ in range(25):  # 5 s of silence on the new timeline; the ticker runs each 1 s
                now[0] += 0.2
                await asyncio.sleep(0.1)
            # the consumer hears "not valid" (outputs time their repeats on the monotonic clock)
            last_ths = ""
            with contextlib.suppress(BlockingIOError):
                while True:
                    for line in rx.recv(4096).decode().split("\r\n"):
                        if line[3:6] == "THS":
                            last_ths = line
            assert last_ths.split(",")[2].startswith("V"), last_ths
            # and so must the API and the console, which read the engine's wall-clock timing
            h = rt.heading()
            assert h["mode"] == "V" and h["heading_deg"] is None, h
        finally:
            await rt.stop()
            rx.close()

    asyncio.run(asyncio.wait_for(scenario(), 30))
