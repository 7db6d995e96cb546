"""Corrected heading out as NMEA to downstream consumers (radar, fire control, the ACU).

An :class:`Output` is one consumer: which sentences it gets (``HDT``, ``THS``), the talker id,
the rate, and which GPS sentences are passed through to it. Its :class:`Transport` moves bytes:
UDP (unicast or multicast), a TCP server (any number of clients), a serial port, or a device
source's own link (the heading the ACU should use, over the ACU's port).

Timing: a new heading is sent at once unless the consumer's rate budget was spent less than a
period ago (then it goes out at the next tick); the tick repeats the latest heading at the rate
so a consumer sees a steady stream. Mode ``V`` (no valid heading) sends ``THS,,V`` and no HDT:
HDT has no validity field, and a number without one would be taken as true. Writing never
blocks the engine: transports buffer a bounded amount and drop (counted) past it.
"""

from __future__ import annotations

from app.outputs.core import Output, OutputHealth
from app.outputs.transports import (
    CallbackTransport,
    SerialTransport,
    TcpServerTransport,
    Transport,
    UdpTransport,
)

__all__ = [
    "CallbackTransport",
    "Output",
    "OutputHealth",
    "SerialTransport",
    "TcpServerTransport",
    "Transport",
    "UdpTransport",
]
