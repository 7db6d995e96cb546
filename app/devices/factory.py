"""Configuration -> source objects. The one place that knows every kind."""

from __future__ import annotations

import asyncio
from collections.abc import Iterator, Sequence
from typing import Any

from app.config import (
    GpsdSourceConfig,
    LogSourceConfig,
    SeaTelSourceConfig,
    SerialSourceConfig,
    SnmpSourceConfig,
    SourceConfig,
    TcpServerSourceConfig,
    TcpSourceConfig,
    UdpSourceConfig,
)
from app.devices.acu import PollSource, make_poll_protocol
from app.devices.base import Sink, Source
from app.devices.gpsd import GpsdSource
from app.devices.logreplay import LogSource
from app.devices.serial_port import SerialSource
from app.devices.tcp import TcpClientSource, TcpServerSource
from app.devices.udp import UdpSource


def build_source(cfg: SourceConfig, sink: Sink, **overrides: Any) -> Source:
    """A source for one ``[[sources]]`` entry. ``overrides`` go to the constructor (e.g.
    ``backoff=`` or ``clock=`` in tests)."""
    line_kw: dict[str, Any] = {
        "allow_no_checksum": cfg.allow_no_checksum,
        "max_len": cfg.max_len,
        "no_data_timeout_s": cfg.no_data_timeout_s,
    }
    if isinstance(cfg, SerialSourceConfig):
        return SerialSource(
            cfg.name,
            cfg.role,
            sink,
            device=cfg.device,
            baudrate=cfg.baudrate,
            bytesize=cfg.bytesize,
            parity=cfg.parity,
            stopbits=cfg.stopbits,
            rtscts=cfg.rtscts,
            xonxoff=cfg.xonxoff,
            **(line_kw | overrides),
        )
    if isinstance(cfg, TcpSourceConfig):
        return TcpClientSource(
            cfg.name, cfg.role, sink, host=cfg.host, port=cfg.port, **(line_kw | overrides)
        )
    if isinstance(cfg, TcpServerSourceConfig):
        return TcpServerSource(
            cfg.name,
            cfg.role,
            sink,
            host=cfg.host,
            port=cfg.port,
            max_peers=cfg.max_peers,
            **(line_kw | overrides),
        )
    if isinstance(cfg, UdpSourceConfig):
        return UdpSource(
            cfg.name,
            cfg.role,
            sink,
            port=cfg.port,
            host=cfg.host,
            group=cfg.group,
            interface=cfg.interface,
            reply_to=cfg.reply_address,
            **(line_kw | overrides),
        )
    if isinstance(cfg, GpsdSourceConfig):
        assert cfg.role != "acu"
        return GpsdSource(
            cfg.name,
            cfg.role,
            sink,
            host=cfg.host,
            port=cfg.port,
            device=cfg.device,
            **({"no_data_timeout_s": cfg.no_data_timeout_s} | overrides),
        )
    if isinstance(cfg, LogSourceConfig):
        return LogSource(
            cfg.name,
            cfg.role,
            sink,
            path=cfg.path,
            speed=cfg.speed,
            loop=cfg.loop,
            allow_no_checksum=cfg.allow_no_checksum,
            **overrides,
        )
    if isinstance(cfg, SeaTelSourceConfig):
        return PollSource(
            cfg.name,
            cfg.role,
            sink,
            protocol=make_poll_protocol(cfg.kind, lock_threshold=cfg.lock_threshold),
            device=cfg.device,
            host=cfg.host,
            port=cfg.port,
            baudrate=cfg.baudrate,
            bytesize=cfg.bytesize,
            parity=cfg.parity,
            stopbits=cfg.stopbits,
            poll_hz=cfg.poll_hz,
            reply_timeout_s=cfg.reply_timeout_s,
            **({"no_data_timeout_s": cfg.no_data_timeout_s} | overrides),
        )
    if isinstance(cfg, SnmpSourceConfig):
        from app.devices.acu_snmp import load_model
        from app.devices.snmp import SnmpSource  # pysnmp is imported only when one is used

        return SnmpSource(
            cfg.name,
            cfg.role,
            sink,
            model=load_model(cfg.model).with_oids(cfg.oids),
            host=cfg.host,
            port=cfg.port,
            community=cfg.community,
            write_community=cfg.write_community,
            version=cfg.version,
            poll_hz=cfg.poll_hz,
            timeout_s=cfg.timeout_s,
            lock_threshold=cfg.lock_threshold,
            **({"no_data_timeout_s": cfg.no_data_timeout_s} | overrides),
        )
    raise ValueError(f"source kind {cfg.kind!r} has no transport")  # pragma: no cover


def build_sources(cfgs: Sequence[SourceConfig], sink: Sink, **overrides: Any) -> list[Source]:
    return [build_source(c, sink, **overrides) for c in cfgs]


class Sources:
    """The configured sources as one group: start, stop, look up, health."""

    def __init__(self, sources: Sequence[Source]) -> None:
        names = [s.name for s in sources]
        if len(set(names)) != len(names):
            raise ValueError(f"source names are not unique: {names}")
        self._by_name = {s.name: s for s in sources}

    @classmethod
    def from_config(cls, cfgs: Sequence[SourceConfig], sink: Sink, **overrides: Any) -> Sources:
        return cls(build_sources(cfgs, sink, **overrides))

    def __iter__(self) -> Iterator[Source]:
        return iter(self._by_name.values())

    def __len__(self) -> int:
        return len(self._by_name)

    def __getitem__(self, name: str) -> Source:
        return self._by_name[name]

    def start(self) -> None:
        """Start every source in the running loop (each reconnects on its own)."""
        for s in self._by_name.values():
            s.start()

    async def stop(self) -> None:
        """Stop every source and wait for them (never raises for a source's trouble)."""
        await asyncio.gather(*(s.stop() for s in self._by_name.values()), return_exceptions=True)

    def health(self) -> list[dict[str, Any]]:
        return [s.health() for s in self._by_name.values()]
