"""One output consumer: what it gets, how often; the bytes go through a Transport."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from app.nmea import build
from app.outputs.transports import Transport

HEADING_SENTENCES = frozenset({"HDT", "THS"})
PASSTHROUGH_SENTENCES = frozenset({"GGA", "RMC", "VTG", "GNS", "GLL"})


@dataclass
class OutputHealth:
    sent_sentences: int = 0
    sent_headings: int = 0
    passed_through: int = 0
    last_sent: float | None = None
    last_mode: str | None = None
    errors: int = 0
    last_error: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)


class Output:
    def __init__(
        self,
        name: str,
        transport: Transport,
        *,
        sentences: Iterable[str] = ("HDT", "THS"),
        talker: str = "IN",
        rate_hz: float = 10.0,
        passthrough: Iterable[str] = (),
        clock: Callable[[], float] = time.monotonic,
        max_age_s: float = 2.0,
        decimals: int = 2,
    ) -> None:
        sent = {s.upper() for s in sentences}
        bad = sent - HEADING_SENTENCES
        if bad:
            raise ValueError(f"outputs.{name}.sentences: unknown {sorted(bad)} (HDT, THS)")
        pt = {s.upper() for s in passthrough}
        bad = pt - PASSTHROUGH_SENTENCES
        if bad:
            raise ValueError(
                f"outputs.{name}.passthrough: unknown {sorted(bad)} "
                f"({', '.join(sorted(PASSTHROUGH_SENTENCES))})"
            )
        if not (len(talker) == 2 and talker.isalnum() and talker.isupper()):
            raise ValueError(f"outputs.{name}.talker: {talker!r} is not a two-letter talker id")
        if not 0.1 <= rate_hz <= 50.0:
            raise ValueError(f"outputs.{name}.rate_hz: {rate_hz!r} not in [0.1, 50]")
        self.name = name
        self.transport = transport
        self.sentences = tuple(s for s in ("HDT", "THS") if s in sent)
        self.passthrough = frozenset(pt)
        self.talker = talker
        self.period_s = 1.0 / rate_hz
        self._clock = clock
        self._latest: tuple[float | None, str] = (None, "V")
        self._pending = False
        self._last_sent = -1e18  # any send, fresh or repeated
        self._last_fresh = -1e18  # the last send of a new heading
        # the rate cap is a token bucket: refilled at rate_hz / 0.9 (10 % slack, so a 10 Hz
        # compass into a 10 Hz output is never halved by jitter), holding at most BURST sends,
        # so one late sentence does not push every later one back (a "time since the last send"
        # rule carries such a hold over from heading to heading)
        self._tokens = self.BURST
        self._tokens_t: float | None = None
        self._fresh_t = -1e18  # when the latest heading was offered
        # when :meth:`tick` next has something to do (what next_tick_in counts down to), kept
        # up to date at every change, so a simulated clock can read it instead of a timer
        self.due_at = self._due()
        self.max_age_s = max_age_s
        if decimals not in (1, 2):
            raise ValueError(f"outputs.{name}.decimals: {decimals!r} not 1 or 2")
        self.decimals = decimals
        self.health = OutputHealth()
        # (heading, mode) -> the bytes sent for it and how many sentences (None: not valid)
        self._built: dict[tuple[float | None, str] | None, tuple[bytes, int]] = {}

    # ---------------------------------------------------------------------------- heading

    def offer_heading(self, heading_deg: float | None, mode: str) -> bool:
        """A new corrected heading: sent now unless the rate cap's bucket is empty (then at the
        next tick that finds a token). Repeats do not count against the cap: a keep-alive sent
        a moment before a fresh heading must not hold the fresh one back.

        Returns True when this heading is held and none was held before: the next tick is then
        due sooner (see :meth:`next_tick_in`)."""
        now = self._clock()
        self._latest = (heading_deg, mode)
        self._fresh_t = now
        if self._take_token(now):
            self._send(now, fresh=True)
            return False
        held = self._pending
        self._pending = True
        self.due_at = self._due()
        return not held

    BURST = 2.0

    def _take_token(self, now: float) -> bool:
        tokens = self._tokens
        if self._tokens_t is not None:
            # min(BURST, tokens + max(0.0, refill)), without the calls (once per compass sample)
            refill = (now - self._tokens_t) / (0.9 * self.period_s)
            if refill > 0.0:
                tokens += refill
                if tokens > self.BURST:
                    tokens = self.BURST
        self._tokens_t = now
        if tokens >= 1.0:
            self._tokens = tokens - 1.0
            return True
        self._tokens = tokens
        return False

    def next_tick_in(self) -> float:
        """Seconds from now until :meth:`tick` has something to do (0.0: now): the held
        heading's token, else the next keep-alive repeat. A runtime calls ``tick`` then instead
        of polling it; a ``tick`` at any other time sends nothing and changes nothing that
        matters (the bucket refills linearly, whenever it is looked at)."""
        # a nanosecond past: float rounding must not leave the tick at that moment short
        return max(0.0, self.due_at + 1e-9 - self._clock())

    def _due(self) -> float:
        """When :meth:`tick` next has something to do, on this output's clock: the held
        heading's token, else the next keep-alive repeat."""
        p = self.period_s
        if self._pending:
            if self._tokens_t is None:  # pragma: no cover - a held heading found the bucket
                return -math.inf
            return self._tokens_t + (1.0 - self._tokens) * 0.9 * p
        return max(self._last_sent + p, self._last_fresh + 1.5 * p)

    def tick(self) -> None:
        """Called when :meth:`next_tick_in` says (or often, e.g. every 20 ms): sends a held
        heading once the cap allows, and repeats the latest when no new one came for 1.5
        periods (a steady stream for consumers that expect one; never in between a compass
        keeping the rate). A heading older than ``max_age_s`` is repeated as not valid (THS
        mode V), whatever the engine last said."""
        now = self._clock()
        if self._pending:
            if self._take_token(now):
                self._send(now, fresh=True)
            else:
                self.due_at = self._due()
        elif now - self._last_sent >= self.period_s and (
            now - self._last_fresh >= 1.5 * self.period_s
        ):
            self._send(now, fresh=False)

    def _send(self, now: float, *, fresh: bool) -> None:
        latest = self._latest
        heading, mode = latest
        if now - self._fresh_t > self.max_age_s:
            heading, mode = None, "V"  # nothing new for too long: not a heading to trust
        # the bytes depend on the heading and the mode only (talker, decimals and sentences are
        # this output's): built once per value (a parked vehicle's compass says a few values)
        key = latest if heading is not None and mode != "V" else None  # (heading, mode)
        built = self._built.get(key)
        if built is None:
            built = self._build(heading, mode)  # raises on a value not to send (not memoised)
            if len(self._built) >= self.BUILT_MAX:
                self._built.clear()
            self._built[key] = built
        self._pending = False
        self._last_sent = now
        if fresh:
            self._last_fresh = now
            self.due_at = now + 1.5 * self.period_s  # _due(), as last_sent = last_fresh = now
        else:
            self.due_at = self._due()
        data, n = built
        if not n:
            return
        self._write(data, n)
        health = self.health
        health.sent_headings += 1
        health.last_mode = mode if key is not None else "V"

    BUILT_MAX = 1024  # distinct (heading, mode) kept before the memo starts afresh

    def _build(self, heading: float | None, mode: str) -> tuple[bytes, int]:
        """The HDT / THS lines for this heading and mode, as sent: (bytes, how many)."""
        valid = heading is not None and mode != "V"
        lines: list[str] = []
        for s in self.sentences:
            if s == "HDT":
                if valid:
                    assert heading is not None
                    lines.append(build.hdt(heading, talker=self.talker, decimals=self.decimals))
            else:
                lines.append(
                    build.ths(
                        heading if valid else None,
                        mode if valid else "V",
                        talker=self.talker,
                        decimals=self.decimals,
                    )
                )
        return "".join(f"{line}\r\n" for line in lines).encode("ascii"), len(lines)

    # ---------------------------------------------------------------------------- pass-through

    def offer_sentence(self, kind: str, line: str) -> None:
        """A received GPS sentence, passed through as received if this consumer wants it."""
        if kind in self.passthrough:
            self._write(f"{line}\r\n".encode("ascii", "replace"), 1)
            self.health.passed_through += 1

    def _write(self, data: bytes, n_sentences: int) -> None:
        try:
            self.transport.send(data)
        except Exception as e:  # a consumer's failure never reaches the engine
            self.health.errors += 1
            self.health.last_error = f"{type(e).__name__}: {e}"
            return
        self.health.sent_sentences += n_sentences
        self.health.last_sent = time.time()

    def health_dict(self) -> dict[str, Any]:
        h = self.health
        return {
            "name": self.name,
            "transport": self.transport.describe(),
            "sentences": list(self.sentences),
            "passthrough": sorted(self.passthrough),
            "talker": self.talker,
            "rate_hz": round(1.0 / self.period_s, 3),
            "sent_sentences": h.sent_sentences,
            "sent_headings": h.sent_headings,
            "passed_through": h.passed_through,
            "last_sent": h.last_sent,
            "last_mode": h.last_mode,
            "errors": h.errors,
            "last_error": h.last_error or self.transport.last_error,
            **self.transport.health(),
        }
