"""Configuration -> source objects, through the table of every source kind.

:data:`DRIVERS` is the one list of kinds (gpsd's driver array): each entry is the
:class:`~app.devices.driver.Driver` its module declares (name, configuration model,
``from_config``). The configuration's ``[[sources]]`` union, its list of kinds and the kinds an
output may write back to are all read from it (``app/config.py``). Adding a device: docs/devices.md
"Adding a device".
"""

from __future__ import annotations

import asyncio
from collections.abc import Iterator, Sequence
from typing import Any, Final

from app.devices import acu, acu_snmp, gpsd, logreplay, serial_port, tcp, udp
from app.devices.base import Sink, Source
from app.devices.driver import Driver, SourceBase

#: Every source kind, in the order the configuration's messages list them.
DRIVERS: Final[tuple[Driver[Any], ...]] = (
    serial_port.DRIVER,
    tcp.CLIENT_DRIVER,
    tcp.SERVER_DRIVER,
    udp.DRIVER,
    gpsd.DRIVER,
    logreplay.DRIVER,
    acu.SEATEL_DRIVER,
    acu_snmp.DRIVER,
)
BY_KIND: Final[dict[str, Driver[Any]]] = {d.kind: d for d in DRIVERS}
if len(BY_KIND) != len(DRIVERS):  # pragma: no cover
    raise TypeError("two drivers declare the same kind")


def build_source(cfg: SourceBase, sink: Sink, **overrides: Any) -> Source:
    """A source for one ``[[sources]]`` entry. ``overrides`` go to the constructor (e.g.
    ``backoff=`` or ``clock=`` in tests)."""
    driver = BY_KIND.get(cfg.kind)
    if driver is None or not isinstance(cfg, driver.config):  # pragma: no cover
        raise ValueError(f"source kind {cfg.kind!r} has no transport")
    return driver.from_config(cfg, sink, overrides)


def build_sources(cfgs: Sequence[SourceBase], sink: Sink, **overrides: Any) -> list[Source]:
    return [build_source(c, sink, **overrides) for c in cfgs]


class Sources:
    """The configured sources as one group: start, stop, look up, health."""

    def __init__(self, sources: Sequence[Source]) -> None:
        names = [s.name for s in sources]
        if len(set(names)) != len(names):
            raise ValueError(f"source names are not unique: {names}")
        self._by_name = {s.name: s for s in sources}

    @classmethod
    def from_config(cls, cfgs: Sequence[SourceBase], sink: Sink, **overrides: Any) -> Sources:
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
