"""Sea Tel DAC antenna controller, poll-based monitor protocol (sans-I/O).

Source: Sea Tel's public "DAC-03/2200 User Interface Description" (v4.20, doc 122761). What it
states, and what we rely on:

==========  ======================  =====================================================
we send     the DAC replies          meaning (``aaaa``: tenths of a degree, 0000-3599)
==========  ======================  =====================================================
``H``       ``RaaaaHaaaa`` CR LF >   relative azimuth (to the bow), ship heading in use
``P``       ``EaaaaAaaaaCaaaa`` ...  elevation, azimuth (true/magnetic), cross-level
``%``       ``Lnnnn`` ... CR LF >    signal level
``Baaaa``   (none)                   set ship heading to aaa.a° (control code)
==========  ======================  =====================================================

What is **inferred** (not stated in that table; check against the unit on site):

* requests are the bare code characters with no terminator; a reply ends with CR LF and the
  ``>`` prompt, which we strip; text after the number in a signal reply (``Lnnnn RL``) is
  ignored; elevation and cross-level may carry a ``-`` sign;
* the ACU's own tracking/lock state is not read (the ``S`` status bits are not documented in
  the part we have): **mode and lock are derived from the signal**: ``T`` and locked when the
  signal is at or above the configured ``lock_threshold``, else ``S`` and not locked;
* the azimuth of the ``P`` reply is taken as the absolute azimuth the ACU believes it points
  at (``az_true``), the ship heading of the ``H`` reply as ``hdg_used``;
* the satellite id and longitude are not available: ``sat_id`` and ``sat_lon`` are ``None``
  (the engine then cannot detect a wrong satellite from the ACU; the tracking-lock gate and
  the reference-azimuth plausibility gates still apply).

One ``PSATS`` value is produced per ``H`` reply, with the latest ``P`` and ``%`` values if
they are fresh (answered in this poll cycle or the one before); older values count as unknown,
so a DAC that stops answering ``%`` is never reported as locked on an old signal level.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import ClassVar

from app.nmea.sentences import PSATS

_H = re.compile(r"R(\d{4})H(\d{4})")
_P = re.compile(r"E(-?\d{3,4})A(\d{4})C(-?\d{3,4})")
_L = re.compile(r"L(\d{1,5})(?:\D.*)?")
_S = re.compile(r"S(.{4})L(\d{1,5})(?:\D.*)?")

MAX_REPLY = 128  # a reply longer than this is garbage: dropped
STALE_CYCLES = 2


@dataclass(frozen=True, slots=True)
class AcuReply:
    """One reply line: ``status`` when it completed a status, ``reject`` (a reason key) when it
    could not be understood, neither for a reply that only updated remembered values."""

    text: str
    status: PSATS | None = None
    reject: str | None = None


class SeaTelDac:
    """State machine of the DAC monitor dialogue: requests out, replies in, PSATS values out."""

    name: ClassVar[str] = "seatel"
    default_baudrate: ClassVar[int] = 9600  # M&C port of DAC-2202/2302/2200 (4800 on DAC-03/97)

    def __init__(self, lock_threshold: float) -> None:
        self.lock_threshold = lock_threshold
        self._buf = ""
        self.el_deg: float | None = None
        self.az_deg: float | None = None
        self.cross_level_deg: float | None = None
        self.signal: float | None = None
        self._p_age = STALE_CYCLES + 1  # H replies since the last P / % reply
        self._l_age = STALE_CYCLES + 1

    def poll_requests(self) -> list[bytes]:
        """The requests of one poll cycle, in order (``H`` last: it completes the status)."""
        return [b"%", b"P", b"H"]

    def heading_command(self, heading_deg: float) -> bytes:
        """``Baaaa``: tell the DAC the ship heading (the corrected heading)."""
        tenths = round(heading_deg * 10.0) % 3600
        return f"B{tenths:04d}".encode("ascii")

    def feed(self, data: bytes) -> list[AcuReply]:
        """Bytes from the DAC -> the replies they completed."""
        text = self._buf + data.decode("latin-1")
        parts = re.split(r"[\r\n>]+", text)
        self._buf = parts.pop()
        if len(self._buf) > MAX_REPLY:
            self._buf = ""
        out: list[AcuReply] = []
        for part in parts:
            line = part.strip()
            if line:
                out.append(self.reply(line))
        return out

    def reply(self, line: str) -> AcuReply:
        """Interpret one reply line."""
        if len(line) > MAX_REPLY or not line.isprintable():
            return AcuReply(line[:MAX_REPLY], reject="seatel.garbage")
        if m := _H.fullmatch(line):
            rel, hdg = int(m[1]), int(m[2])
            if rel >= 3600 or hdg >= 3600:
                return AcuReply(line, reject="seatel.out_of_range")
            return AcuReply(line, status=self._status(rel / 10.0, hdg / 10.0))
        if m := _P.fullmatch(line):
            el, az, cl = int(m[1]), int(m[2]), int(m[3])
            if abs(el) > 900 or az >= 3600:
                return AcuReply(line, reject="seatel.out_of_range")
            self.el_deg, self.az_deg, self.cross_level_deg = el / 10.0, az / 10.0, cl / 10.0
            self._p_age = 0
            return AcuReply(line)
        if m := (_L.fullmatch(line) or _S.fullmatch(line)):
            self.signal = float(m[m.lastindex or 1])
            self._l_age = 0
            return AcuReply(line)
        return AcuReply(line, reject="seatel.unknown_reply")

    def _status(self, rel_deg: float, hdg_deg: float) -> PSATS:
        p_fresh = self._p_age < STALE_CYCLES
        l_fresh = self._l_age < STALE_CYCLES
        self._p_age += 1
        self._l_age += 1
        signal = self.signal if l_fresh else None
        locked = signal is not None and signal >= self.lock_threshold
        return PSATS(
            time_s=None,
            mode="T" if locked else "S",
            locked=locked,
            sat_id=None,
            sat_lon_deg=None,
            az_rel_deg=rel_deg,
            az_true_deg=self.az_deg if p_fresh else None,
            hdg_used_deg=hdg_deg,
            el_deg=self.el_deg if p_fresh else None,
            signal=signal,
        )


class FakeDac:
    """A tiny DAC peer for tests and the simulator: answers ``H``, ``P``, ``%`` from its state
    and takes ``Baaaa`` as the new ship heading (sans-I/O: bytes in, bytes out)."""

    def __init__(
        self,
        rel_az_deg: float = 45.0,
        ship_heading_deg: float = 90.0,
        el_deg: float = 43.0,
        cross_level_deg: float = 0.0,
        signal: int = 2000,
    ) -> None:
        self.rel_az_deg = rel_az_deg
        self.ship_heading_deg = ship_heading_deg
        self.el_deg = el_deg
        self.cross_level_deg = cross_level_deg
        self.signal = signal
        self.headings_received: list[float] = []
        self._buf = b""

    @staticmethod
    def _t(deg: float) -> str:
        return f"{round(deg * 10) % 3600:04d}"

    def respond(self, data: bytes) -> bytes:
        buf = self._buf + data
        out = b""
        i = 0
        while i < len(buf):
            c = buf[i : i + 1]
            if c == b"B":
                if len(buf) - i < 5:
                    break  # wait for the four digits
                digits = buf[i + 1 : i + 5]
                if digits.isdigit():
                    self.ship_heading_deg = int(digits) / 10.0
                    self.headings_received.append(self.ship_heading_deg)
                i += 5
                continue
            if c == b"H":
                out += f"R{self._t(self.rel_az_deg)}H{self._t(self.ship_heading_deg)}\r\n>".encode()
            elif c == b"P":
                az = (self.rel_az_deg + self.ship_heading_deg) % 360.0
                el = round(self.el_deg * 10)
                cl = round(self.cross_level_deg * 10)
                out += f"E{el:04d}A{self._t(az)}C{cl:04d}\r\n>".encode()
            elif c == b"%":
                out += f"L{self.signal:04d}\r\n>".encode()
            i += 1
        self._buf = buf[i:]
        return out
