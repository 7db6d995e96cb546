"""Sans-I/O NMEA 0183 codec: bytes -> framed lines -> typed sentences; typed values -> lines.

    from app.nmea import Framer, parse
    framer = Framer()
    for line in framer.feed(chunk):
        result = parse(line)   # a typed sentence, NoData, Unknown, or Rejected(reason, detail, line)

See docs/nmea.md for what is accepted and rejected, and the builders' precision.
"""

from app.nmea.build import (
    checksum,
    encode_line,
    format_sentence,
    gga,
    gll,
    gns,
    hdg,
    hdm,
    hdt,
    psats,
    rmc,
    sentence,
    ths,
    txt,
    vtg,
    xdr,
)
from app.nmea.framing import Framer
from app.nmea.logfile import LogError, LogRecord, format_log_line, iter_log, parse_log_line
from app.nmea.parse import REASONS, parse
from app.nmea.sentences import (
    GGA,
    GLL,
    GNS,
    HDG,
    HDM,
    HDT,
    PSATS,
    RMC,
    THS,
    TXT,
    VTG,
    XDR,
    AcuMode,
    NoData,
    ParseResult,
    Rejected,
    Sentence,
    ThsMode,
    Unknown,
)

__all__ = [
    "GGA",
    "GLL",
    "GNS",
    "HDG",
    "HDM",
    "HDT",
    "PSATS",
    "REASONS",
    "RMC",
    "THS",
    "TXT",
    "VTG",
    "XDR",
    "AcuMode",
    "Framer",
    "LogError",
    "LogRecord",
    "NoData",
    "ParseResult",
    "Rejected",
    "Sentence",
    "ThsMode",
    "Unknown",
    "checksum",
    "encode_line",
    "format_log_line",
    "format_sentence",
    "gga",
    "gll",
    "gns",
    "hdg",
    "hdm",
    "hdt",
    "iter_log",
    "parse",
    "parse_log_line",
    "psats",
    "rmc",
    "sentence",
    "ths",
    "txt",
    "vtg",
    "xdr",
]
