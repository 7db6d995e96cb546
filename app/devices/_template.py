"""Template driver: a complete, minimal source kind to copy (docs/devices.md "Adding a device").

This module is real code — linted, type-checked and exercised by tests/devices/test_devices_template.py —
but it is *not registered*: it is not in :data:`app.devices.factory.DRIVERS`, so ``kind =
"template"`` is not a valid configuration. (gpsd ships its ``driver_proto.c`` the same way: a
prototype that is compiled against the real interface but is in no driver array.)

What it does, as an example: it reads NMEA lines from a TCP device server, and after each connect
sends one optional ``hello`` line (some multiplexers stream only after a start command). What a
driver writes is only the part that differs between devices: how to *open* a link. Reconnect with
backoff, recycling a silent link, framing, parsing, health and delivery to the runtime are the
base class's (app/devices/base.py); a device that does not speak NMEA lines overrides
``_on_data`` as the gpsd and poll-ACU sources do.

To make a new kind ``foo`` from it:

1. Copy this file to ``app/devices/foo.py``; rename ``Template*`` to ``Foo*`` and the kind
   ``"template"`` to ``"foo"`` in the three places it appears (the model's ``Literal``, the
   class's ``kind``, the :class:`Driver`).
2. Put the device's own keys in the model (pydantic ``Field`` bounds; a validator that raises
   ``ValueError`` gives the one-line configuration error naming the key).
3. Write ``_open`` (and the constructor's detail for the health page).
4. Add ``foo.DRIVER`` to ``DRIVERS`` in app/devices/factory.py (with ``foo`` in the import line
   above it). The configuration, its error messages and the factory now know the kind.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

from pydantic import Field

from app.configbase import Port
from app.devices.base import LineSource, Link, Role, Sink
from app.devices.driver import Driver, SourceBase, line_options
from app.devices.tcp import open_tcp

# -------------------------------------------------------------------------------------------------
# 1. The configuration: one [[sources]] entry of this kind. SourceBase brings name, role,
#    allow_no_checksum, max_len and no_data_timeout_s; ``kind`` is the discriminator.


class TemplateSourceConfig(SourceBase):
    kind: Literal["template"]
    host: str = Field(min_length=1)
    port: Port
    hello: str | None = Field(None, min_length=1, max_length=80)  # sent after each connect


# -------------------------------------------------------------------------------------------------
# 2. The source: how to open one link. Everything else is inherited.


class TemplateSource(LineSource):
    """NMEA lines from a TCP device server that may want a start line first."""

    kind = "template"  # shown in the health page; the same as the configuration's kind

    def __init__(
        self,
        name: str,
        role: Role | None,
        sink: Sink,
        *,
        host: str,
        port: int,
        hello: str | None = None,
        **kw: Any,
    ) -> None:
        super().__init__(name, role, sink, **kw)
        self.host, self.port, self.hello = host, port, hello
        self._health.detail.update({"address": f"{host}:{port}"})  # what health() shows

    async def _open(self) -> Link:
        # raise OSError on failure: the base logs it, counts it and retries with backoff
        link = await open_tcp(self.host, self.port)
        if self.hello is not None:
            await link.write(self.hello.encode("ascii", "replace") + b"\r\n")
        return link


# -------------------------------------------------------------------------------------------------
# 3. The declaration: name, configuration model, from_config, and whether an output may write
#    the heading back over it (``to_acu``). ``overrides`` (tests: ``backoff=``, ``clock=``) win.


def _from_config(
    cfg: TemplateSourceConfig, sink: Sink, overrides: Mapping[str, Any]
) -> TemplateSource:
    return TemplateSource(
        cfg.name,
        cfg.role,
        sink,
        host=cfg.host,
        port=cfg.port,
        hello=cfg.hello,
        **(line_options(cfg) | dict(overrides)),
    )


DRIVER = Driver("template", TemplateSourceConfig, _from_config, writable=True)
