"""Framing: arbitrary byte chunks -> complete NMEA lines.

Theory of operation
-------------------
A byte stream from a serial port, a socket or a file is cut into lines at CR, LF or CR LF (any
mix; empty lines are skipped). Within a line, a sentence begins at a start character (``$`` or
``!``) and runs to the line end. Everything else is dropped and counted in
:attr:`Framer.dropped` under one reason key per dropped piece:

==============  ==================================================================================
``garbage``     bytes outside any sentence: a line with no start character, or the text before it
                (IEC 61162-450 tag blocks ``\\...\\`` land here too)
``truncated``   a sentence cut short by a new start character before its line end (an overrun,
                or a device restarting mid-sentence); the new sentence is kept
``too_long``    a sentence longer than ``max_len`` (which counts ``$`` through CR LF, so at most
                ``max_len - 2`` characters are kept); the rest of its line is discarded
``non_ascii``   a sentence holding a byte outside printable ASCII (0x20-0x7E): NUL, controls,
                8-bit bytes
==============  ==================================================================================

The framer never raises and never grows: at most ``max_len`` bytes are held between calls.

Why the default limit is :data:`DEFAULT_MAX_LEN` (256), not the standard's 82: IEC 61162-1 says
a sentence is at most 82 characters, ``$`` through CR LF, and real receivers do not keep to it.
A receiver in high-precision mode sends GGA/RMC with 7 to 8 decimals of a minute (a Skytraq
GGA of 87 characters in gpsd's regression logs), SkyTraq's ``$PSTI,030`` takes 100, MTK's
``$PMTKCHN`` 203. gpsd takes sentences of up to ``NMEA_MAX`` = 102 characters: its gpsd.h
explains the number by receivers that exceed 82 (the TN-200, SiRF's GSW 2.3.2, a 91-character
GGA from the Trimble BX-960, a 100-character PSTI from the Skytraq S2525F8), and its
driver_nmea0183.c drops anything longer as an overlong packet. 256 takes every sentence of those logs and keeps the framer's memory bounded
at 256 bytes a stream; a merged or runaway line that a longer limit lets through is refused by
the field checks of :func:`app.nmea.parse.parse` (gpsd relies on the length alone for that). A
stream that must be held to the standard passes ``max_len=82``.
Lines are returned as ``str`` without the line end; they are *not* checked further (checksum
and fields are :func:`app.nmea.parse.parse`'s job).
"""

from __future__ import annotations

_IDLE = 0  # no sentence started on this line
_IN = 1  # collecting a sentence into _buf
_DROP = 2  # the current sentence was dropped (too long): discard until line end or new start

DEFAULT_MAX_LEN = 256
"""The default longest sentence, ``$`` through CR LF (the module docstring says why)."""

_DOLLAR = 0x24
_BANG = 0x21


class Framer:
    """Incremental NMEA line framer. ``feed`` bytes as they come; get complete lines back."""

    __slots__ = ("_buf", "_garbage_run", "_limit", "_state", "dropped", "lines", "max_len")

    def __init__(self, max_len: int = DEFAULT_MAX_LEN) -> None:
        if max_len < 4:
            raise ValueError("max_len must be at least 4 ($, one character, CR LF)")
        self.max_len = max_len
        self._limit = max_len - 2  # characters from the start character to the end, CR LF excluded
        self.dropped: dict[str, int] = {}
        """Dropped pieces by reason key (``garbage``, ``truncated``, ``too_long``, ``non_ascii``)."""
        self.lines = 0
        """Lines returned so far."""
        self._buf = b""
        self._state = _IDLE
        self._garbage_run = False  # garbage on the current line already counted

    def feed(self, data: bytes | bytearray | memoryview) -> list[str]:
        """Consume a chunk; return the lines it completed (possibly none)."""
        if not data:
            return []
        parts = bytes(data).replace(b"\r", b"\n").split(b"\n")
        tail = parts.pop()  # after the last line end: the start of a line not yet complete
        out: list[str] = []
        i = 0
        if parts and (self._state != _IDLE or self._garbage_run):
            # the first piece ends a line begun in an earlier chunk
            self._consume(parts[0])
            self._end_line(out)
            i = 1
        limit = self._limit
        for k in range(i, len(parts)):
            seg = parts[k]
            if not seg:
                continue
            c = seg[0]
            if (
                c in (_DOLLAR, _BANG)
                and len(seg) <= limit
                and seg.find(b"$", 1) < 0
                and seg.find(b"!", 1) < 0
            ):
                # fast path: one whole sentence on its own line
                s = seg.decode("latin-1")
                if s.isascii() and s.isprintable():
                    out.append(s)
                else:
                    self._count("non_ascii")
            else:
                self._consume(seg)
                self._end_line(out)
        if tail:
            self._consume(tail)
        self.lines += len(out)
        return out

    def flush(self) -> list[str]:
        """End of stream: return the pending sentence (a last line without a line end), if any."""
        out: list[str] = []
        self._end_line(out)
        self.lines += len(out)
        return out

    def reset(self) -> None:
        """Forget the pending partial line (e.g. after a reconnect); a pending sentence is
        counted as ``truncated``."""
        if self._state == _IN:
            self._count("truncated")
        self._state = _IDLE
        self._buf = b""
        self._garbage_run = False

    # ------------------------------------------------------------------------------------------

    def _count(self, reason: str) -> None:
        d = self.dropped
        d[reason] = d.get(reason, 0) + 1

    def _consume(self, seg: bytes) -> None:
        """Take a piece of a line (no CR/LF inside), which may hold start characters."""
        while seg:
            d = seg.find(b"$")
            e = seg.find(b"!")
            j = e if d < 0 else (d if e < 0 or d < e else e)
            if j < 0:
                self._append(seg)
                return
            if j:
                self._append(seg[:j])
            if self._state == _IN:
                self._count("truncated")
            self._state = _IN
            self._garbage_run = False
            self._buf = seg[j : j + 1]
            seg = seg[j + 1 :]

    def _append(self, data: bytes) -> None:
        st = self._state
        if st == _IN:
            if len(self._buf) + len(data) > self._limit:
                self._count("too_long")
                self._state = _DROP
                self._buf = b""
            else:
                self._buf += data
        elif st == _IDLE and not self._garbage_run:
            self._count("garbage")
            self._garbage_run = True
        # _DROP: the rest of an over-long sentence, already counted

    def _end_line(self, out: list[str]) -> None:
        if self._state == _IN:
            s = self._buf.decode("latin-1")
            if s.isascii() and s.isprintable():
                out.append(s)
            else:
                self._count("non_ascii")
        self._state = _IDLE
        self._buf = b""
        self._garbage_run = False
