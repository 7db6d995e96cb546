"""Timing faults at an output consumer: a compass whose sentences come with the usual jitter
must neither be held back by up to a period nor dropped by the output's rate limit.

Found by ``bench/latency.py`` (cell ``tcp_nominal_10hz``): a 10 Hz compass into an output at its
default ``rate_hz = 10`` gave a median of 25-45 ms between a compass sentence and its HDT (p99
>100 ms, 5 % of the headings never sent), where the same server's path is ~0.4 ms. Cause, in
``app/outputs/core.py``: ``tick()`` re-sends the latest heading as a keep-alive as soon as one
period has passed since the last send; when that happens a hair before the next compass
sentence (arrival jitter), the fresh heading finds the budget spent (< 0.9 period since the
re-send) and waits for a later tick; from then on the sends stay locked to the ticker, whose
period is not exactly 20 ms, so the hold slowly sweeps 0-100 ms, and where it exceeds a period
the held heading is replaced before it is sent (dropped).

The output is driven as the runtime drove it when these were found (``offer_heading`` per
compass sample, ``tick`` from a ~20 ms ticker) on an injected clock, in integer microseconds;
the bytes go through a real ``CallbackTransport``. Jitter is seeded: the same run every time.
The runtime now ticks each output by a timer when ``Output.next_tick_in`` says something is due
(tests/runtime/test_runtime_cpu.py); ``tick`` at any other moment changes nothing that matters, so a
periodic ticker, the harsher drive, must still meet every rule here.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from app.outputs import CallbackTransport, Output


@dataclass
class Run:
    offered: int
    delays_s: list[float]  # per heading that was sent: offer -> first datagram carrying it

    @property
    def held(self) -> int:
        return sum(1 for d in self.delays_s if d > 0.005)

    @property
    def dropped(self) -> int:
        return self.offered - len(self.delays_s)

    def describe(self) -> str:
        d = sorted(self.delays_s)
        return (
            f"{self.held} of {self.offered} held > 5 ms, {self.dropped} never sent, "
            f"median {d[len(d) // 2] * 1e3:.1f} ms, max {d[-1] * 1e3:.1f} ms"
        )


def run_compass(
    *,
    rate_hz: float,
    compass_period_us: int,
    tick_us: int,
    jitter_us: int,
    seconds: float = 60.0,
    phase_us: int = 7_000,
    seed: int = 1,
    stall: tuple[int, int] | None = None,
) -> Run:
    rng = random.Random(seed)
    now = [0.0]
    sent: list[tuple[float, bytes]] = []
    out = Output(
        "radar",
        CallbackTransport("capture", lambda data: sent.append((now[0], data))),
        sentences=["HDT"],
        rate_hz=rate_hz,
        clock=lambda: now[0],
    )
    n = int(seconds * 1e6 / compass_period_us)
    offers = [phase_us + k * compass_period_us + rng.randint(0, jitter_us) for k in range(n)]
    if stall is not None:  # one sentence arrives late (the machine stalled), the next on time
        offers[stall[0]] += stall[1]
    order = sorted(range(n), key=lambda i: offers[i])
    offered: dict[str, float] = {}
    tick_at, j = 0, 0
    while j < n:
        k = order[j]
        if offers[k] <= tick_at:
            now[0] = offers[k] / 1e6
            heading = 10.0 + 0.01 * k
            offered[f"{heading:.2f}"] = now[0]
            out.offer_heading(heading, "A")
            j += 1
        else:
            now[0] = tick_at / 1e6
            out.tick()
            tick_at += tick_us
    delays: list[float] = []
    seen: set[str] = set()
    for t, data in sent:
        key = data.decode().split(",")[1]
        if key not in seen and key in offered:
            seen.add(key)
            delays.append(t - offered[key])
    return Run(n, delays)


def test_a_10hz_compass_into_the_default_10hz_output_is_not_held_back() -> None:
    # uvloop's millisecond timers make the runtime's 20 ms ticker run a little fast or slow;
    # the compass arrives with up to 1 ms of jitter (serial, OS scheduling)
    r = run_compass(rate_hz=10.0, compass_period_us=100_000, tick_us=19_950, jitter_us=1_000)
    assert r.held <= r.offered // 100, r.describe()


def test_a_10hz_compass_into_the_default_10hz_output_loses_no_heading() -> None:
    r = run_compass(rate_hz=10.0, compass_period_us=100_000, tick_us=20_100, jitter_us=1_000)
    assert r.dropped == 0, r.describe()


def test_an_output_faster_than_the_compass_sends_each_fresh_heading_at_once() -> None:
    # the keep-alive re-sends at 50 Hz must not make a 10 Hz compass wait
    r = run_compass(rate_hz=50.0, compass_period_us=100_000, tick_us=20_000, jitter_us=0)
    assert r.held <= r.offered // 100, r.describe()


def test_after_one_late_sentence_the_following_headings_go_out_at_once_again() -> None:
    # bench.latency's nominal cell after the keep-alive fix still showed a median of 41 ms:
    # one sentence delayed by a 60 ms stall is sent on time's budget, the next one is held for
    # the ticker because the budget now counts from the late send, and so on: the hold carries
    # over from heading to heading (an ideal 20 ms ticker keeps it for good; a real one lets it
    # drift for hundreds of periods). The budget should count from when a held heading was due.
    r = run_compass(rate_hz=10.0, compass_period_us=100_000, tick_us=20_000, jitter_us=0,
                    stall=(100, 60_000))  # fmt: skip
    assert r.held <= 3, r.describe()


def test_a_compass_within_the_slack_goes_out_at_once() -> None:
    # 5 % faster than the output, no jitter: inside the 10 % slack (this holds today)
    r = run_compass(rate_hz=10.0, compass_period_us=95_000, tick_us=20_000, jitter_us=0, phase_us=0)
    assert r.held == 0 and r.dropped == 0, r.describe()
