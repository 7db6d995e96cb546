"""Framer: bytes in arbitrary chunks -> NMEA lines, with every dropped piece counted."""

from __future__ import annotations

import re
from collections import Counter

from hypothesis import given, settings
from hypothesis import strategies as st

from app.nmea import Framer, parse, sentence
from app.nmea.framing import DEFAULT_MAX_LEN
from app.nmea.sentences import GGA, HDT

HDT_LINE = sentence("HCHDT,123.45,T")
GGA_LINE = "$GNGGA,001043.00,4404.14036,N,12118.85961,W,1,12,0.98,1113.0,M,-21.3,M,,*47"


def frame_all(
    data: bytes, chunks: list[int] | None = None, max_len: int = DEFAULT_MAX_LEN
) -> tuple[Framer, list[str]]:
    """Feed ``data`` cut at the given chunk sizes (cycled), then flush: (framer, lines)."""
    f = Framer(max_len)
    out: list[str] = []
    i = 0
    k = 0
    sizes = chunks or [len(data) or 1]
    while i < len(data):
        n = sizes[k % len(sizes)] or 1
        out += f.feed(data[i : i + n])
        i += n
        k += 1
    out += f.flush()
    return f, out


def test_one_sentence_per_line_with_any_line_end() -> None:
    data = f"{HDT_LINE}\r\n{GGA_LINE}\n{HDT_LINE}\r{HDT_LINE}\n\r\n\n".encode()
    f = Framer()
    assert f.feed(data) == [HDT_LINE, GGA_LINE, HDT_LINE, HDT_LINE]
    assert f.dropped == {}
    assert f.lines == 4
    assert parse(HDT_LINE) == HDT("HC", 123.45)


def test_split_reads_at_every_byte_boundary_give_the_same_lines() -> None:
    data = f"{GGA_LINE}\r\n{HDT_LINE}\r\n".encode()
    for size in range(1, len(data) + 1):
        assert frame_all(data, [size])[1] == [GGA_LINE, HDT_LINE], size


def test_a_line_is_returned_only_once_its_line_end_arrives() -> None:
    f = Framer()
    assert f.feed(HDT_LINE.encode()) == []
    assert f.feed(b"\r") == [HDT_LINE]
    assert f.feed(b"\n") == []  # the LF of CR LF is not a second (empty) line
    assert f.dropped == {}


def test_text_before_the_start_character_is_dropped_as_garbage() -> None:
    f = Framer()
    assert f.feed(b"\x00\xffnoise" + HDT_LINE.encode() + b"\r\nno sentence here\r\n") == [HDT_LINE]
    assert f.dropped == {"garbage": 2}


def test_a_sentence_cut_by_a_new_start_is_truncated_and_the_new_one_kept() -> None:
    f = Framer()
    assert f.feed(b"$GPGGA,0010" + HDT_LINE.encode() + b"\r\n") == [HDT_LINE]
    assert f.dropped == {"truncated": 1}


def test_82_characters_including_cr_lf_is_the_standard_limit_when_asked_for() -> None:
    body = "GPXXX," + "1" * 100
    longest = sentence(body[: 80 - 4])  # $ + body + *hh = 80 characters
    assert len(longest) == 80
    too_long = sentence(body[: 80 - 3])
    f = Framer(82)
    assert f.feed(f"{longest}\r\n{too_long}\r\n{HDT_LINE}\r\n".encode()) == [longest, HDT_LINE]
    assert f.dropped == {"too_long": 1}


def test_the_default_limit_takes_what_gpsd_takes_and_more() -> None:
    # gpsd takes up to NMEA_MAX = 102 characters (gpsd.h); a GGA with 7 decimals of a minute,
    # as high-precision receivers send it, is 87 + CR LF; MTK's PMTKCHN up to 203
    hp_gga = sentence(
        "GPGGA,213121.000,3812.1295864,N,12836.8685453,E,2,07,1.2,1102.537,M,-20.300,M,,0000"
    )
    assert len(hp_gga) > 82
    body = "PMTKCHN," + "1" * 300
    at_default = sentence(body[: DEFAULT_MAX_LEN - 6])  # $ + body + *hh + CR LF = 256
    over = sentence(body[: DEFAULT_MAX_LEN - 5])
    assert DEFAULT_MAX_LEN >= 102 and len(at_default) + 2 == DEFAULT_MAX_LEN
    f = Framer()
    data = f"{hp_gga}\r\n{at_default}\r\n{over}\r\n{HDT_LINE}\r\n".encode()
    assert f.feed(data) == [hp_gga, at_default, HDT_LINE]
    assert f.dropped == {"too_long": 1}
    assert isinstance(parse(hp_gga), GGA)


def test_a_very_long_line_fed_in_small_chunks_is_counted_once() -> None:
    data = ("$" + "A" * 5000 + "\r\n" + HDT_LINE + "\r\n").encode()
    f, lines = frame_all(data, [7])
    assert lines == [HDT_LINE]
    assert f.dropped == {"too_long": 1}


def test_non_ascii_and_control_bytes_inside_a_sentence_drop_it() -> None:
    f = Framer()
    lines = f.feed(
        b"$GPHDT,1\x00.0,T*00\r\n$GPHDT,\xb01.0,T*00\r\n$GP\tHDT\r\n" + HDT_LINE.encode()
    )
    assert lines == []
    assert f.flush() == [HDT_LINE]
    assert f.dropped == {"non_ascii": 3}


def test_flush_returns_a_last_line_without_line_end_and_reset_forgets_it() -> None:
    f = Framer()
    f.feed(b"$GPHD")
    f.reset()
    assert f.dropped == {"truncated": 1}
    assert f.feed(b"T,1.0,T*00\r\n") == []  # the tail of the forgotten line is garbage now
    assert f.dropped == {"truncated": 1, "garbage": 1}
    f.feed(HDT_LINE.encode())
    assert f.flush() == [HDT_LINE]
    assert f.flush() == []


def test_binary_noise_without_line_ends_does_not_grow_the_framer() -> None:
    f = Framer()
    for _ in range(200):
        assert f.feed(bytes(range(256)) * 20) == []
    assert f.feed(b"\r\n" + HDT_LINE.encode() + b"\r\n") == [HDT_LINE]
    assert len(f._buf) <= 80  # bounded state: at most one sentence's worth is held


# ----------------------------------------------------------------------------------------------
# properties: an independent whole-stream model of the rules in the framing module's docstring


def model(data: bytes, max_len: int = DEFAULT_MAX_LEN) -> tuple[list[str], Counter[str]]:
    out: list[str] = []
    dropped: Counter[str] = Counter()
    limit = max_len - 2
    for line in re.split(rb"[\r\n]", data):
        head, *pieces = re.split(rb"(?=[$!])", line)
        if head:
            dropped["garbage"] += 1
        for k, piece in enumerate(pieces):
            last = k == len(pieces) - 1
            if len(piece) > limit:
                dropped["too_long"] += 1
            elif not last:
                dropped["truncated"] += 1
            elif all(0x20 <= b <= 0x7E for b in piece):
                out.append(piece.decode())
            else:
                dropped["non_ascii"] += 1
    return out, dropped


NMEA_ISH = st.lists(
    st.one_of(
        st.sampled_from(
            [b"$", b"!", b"\r", b"\n", b"\r\n", b",", b"*", b"\x00", b"\xff", b"A" * 90]
        ),
        st.just(HDT_LINE.encode()),
        st.just(GGA_LINE.encode()),
        st.binary(max_size=20),
    ),
    max_size=30,
).map(b"".join)


@settings(max_examples=300, deadline=None)
@given(data=NMEA_ISH, chunks=st.lists(st.integers(1, 40), min_size=1, max_size=8))
def test_framer_matches_the_whole_stream_model_for_any_chunking(
    data: bytes, chunks: list[int]
) -> None:
    f, out = frame_all(data, chunks)
    lines, dropped = model(data)
    assert out == lines
    assert f.dropped == dict(dropped)


@settings(max_examples=200, deadline=None)
@given(data=st.binary(max_size=600), max_len=st.integers(4, 120))
def test_random_bytes_never_raise_and_lines_are_well_formed(data: bytes, max_len: int) -> None:
    _, lines = frame_all(data, [13], max_len)
    for line in lines:
        assert line[0] in "$!"
        assert "$" not in line[1:] and "!" not in line[1:]
        assert len(line) <= max_len - 2
        assert line.isascii() and line.isprintable()
        parse(line)  # and the parser takes whatever the framer gives it
