"""Building sentences: typed values -> NMEA lines with correct checksums."""

from __future__ import annotations


def checksum(body: str) -> str:
    """XOR of the characters between `$` (or `!`) and `*`, as two upper-case hex digits."""
    x = 0
    for ch in body.encode("ascii"):
        x ^= ch
    return f"{x:02X}"


def sentence(body: str, start: str = "$") -> str:
    """`$<body>*hh` without CR LF. ``body`` is everything between the start character and `*`."""
    return f"{start}{body}*{checksum(body)}"
