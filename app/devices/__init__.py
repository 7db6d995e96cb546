"""Device sources: serial / TCP / UDP / gpsd / log-file / poll-based ACU, behind one interface.

See ``docs/devices.md``. The runtime builds them from the configuration
(``Sources.from_config(config.sources, sink)``), starts them (``sources.start()`` inside the
running loop), receives one :class:`Received` per line in its sink (a plain callable, e.g.
``queue.put_nowait``), reads ``sources.health()``, writes back with
``sources[name].write_heading(heading_deg, nmea_bytes)`` and ends them with
``await sources.stop()``.
"""

from app.devices.base import Backoff, Received, Role, Sink, Source
from app.devices.factory import Sources, build_source, build_sources

__all__ = [
    "Backoff",
    "Received",
    "Role",
    "Sink",
    "Source",
    "Sources",
    "build_source",
    "build_sources",
]
