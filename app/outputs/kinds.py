"""The output kinds: for each ``kind`` of an ``[[outputs]]`` entry, what it needs and its transport.

:data:`OUTPUT_KINDS` is the one list of kinds, as :data:`app.devices.factory.DRIVERS` is for the
sources: the configuration's ``kind`` choices and its per-kind checks (``app/config.py``
``OutputConfig``) and the transport the runtime opens for an output (:func:`output_transport`)
are read from it. An output with ``to_acu`` instead of a kind writes over a device source's own
link; the runtime builds that one, since only it holds the sources.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Final, Literal, Protocol

from app.outputs.transports import SerialTransport, TcpServerTransport, Transport, UdpTransport


class OutputConfig(Protocol):
    """What this table reads of an ``[[outputs]]`` entry (``app.config.OutputConfig`` is one).

    A protocol, not an import of the configuration, which imports this table: no cycle."""

    @property
    def kind(self) -> str | None: ...
    @property
    def host(self) -> str | None: ...
    @property
    def port(self) -> int | None: ...
    @property
    def device(self) -> str | None: ...
    @property
    def baudrate(self) -> int: ...
    @property
    def bytesize(self) -> Literal[5, 6, 7, 8]: ...
    @property
    def parity(self) -> Literal["N", "E", "O", "M", "S"]: ...
    @property
    def stopbits(self) -> float: ...


@dataclass(frozen=True)
class OutputKind:
    kind: str  # the ``kind`` key of its [[outputs]] entries
    problem: Callable[[OutputConfig], str | None]  # what an entry of this kind lacks, or None
    transport: Callable[[OutputConfig], Transport]


def _serial_problem(oc: OutputConfig) -> str | None:
    return None if oc.device else "a serial output needs device"


def _serial(oc: OutputConfig) -> Transport:
    assert oc.device is not None
    return SerialTransport(
        oc.device, oc.baudrate, bytesize=oc.bytesize, parity=oc.parity, stopbits=oc.stopbits
    )


def _udp_problem(oc: OutputConfig) -> str | None:
    if not oc.host or not oc.port:
        return "a udp output needs host and port (the destination)"
    return None


def _udp(oc: OutputConfig) -> Transport:
    assert oc.host is not None and oc.port is not None
    return UdpTransport(oc.host, oc.port)


def _tcp_server_problem(oc: OutputConfig) -> str | None:
    return "a tcp-server output needs port" if oc.port is None else None


def _tcp_server(oc: OutputConfig) -> Transport:
    assert oc.port is not None
    return TcpServerTransport(oc.host or "0.0.0.0", oc.port)


#: Every output kind, in the order the configuration's messages list them.
OUTPUT_KINDS: Final[tuple[OutputKind, ...]] = (
    OutputKind("serial", _serial_problem, _serial),
    OutputKind("udp", _udp_problem, _udp),
    OutputKind("tcp-server", _tcp_server_problem, _tcp_server),
)
BY_KIND: Final[dict[str, OutputKind]] = {k.kind: k for k in OUTPUT_KINDS}


def output_kind_problem(oc: OutputConfig) -> str | None:
    """What the entry lacks for its kind (None: nothing, or no kind)."""
    return BY_KIND[oc.kind].problem(oc) if oc.kind is not None else None


def output_transport(oc: OutputConfig) -> Transport:
    """The transport of an entry with a kind (validated: the kind's keys are there)."""
    assert oc.kind is not None
    return BY_KIND[oc.kind].transport(oc)
