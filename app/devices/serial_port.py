"""Serial-port transport (pyserial-asyncio-fast): opens the device node, nothing else.

A missing device node (USB adapter unplugged) is waited for by checking every 0.25 s whether
the node has reappeared, so a replugged adapter is read again within a fraction of a second,
whatever the backoff had grown to. Use a stable udev name (``/dev/serial/by-id/...`` or a
rule's symlink), not ``/dev/ttyUSB0``, which may come back under another number.
"""

from __future__ import annotations

import asyncio
import os
from collections.abc import Mapping
from typing import Any, Literal

from pydantic import Field

from app.configbase import SerialParams
from app.devices.base import LineSource, Link, ProtocolLink, Role, Sink
from app.devices.driver import Driver, SourceBase, line_options

Parity = Literal["N", "E", "O", "M", "S"]

HOTPLUG_CHECK_S = 0.25


def node_present(device: str) -> bool:
    """Whether the device node exists (a stat on devfs: immediate, not blocking I/O)."""
    return os.path.exists(device)


async def open_serial(
    device: str,
    *,
    baudrate: int,
    bytesize: int = 8,
    parity: Parity = "N",
    stopbits: float = 1,
    rtscts: bool = False,
    xonxoff: bool = False,
) -> ProtocolLink:
    """Open a serial device as a :class:`ProtocolLink` (raises OSError if it cannot)."""
    import serial_asyncio_fast

    if not node_present(device):
        raise FileNotFoundError(f"{device}: no such device")
    link = ProtocolLink(key=device)
    transport, _ = await serial_asyncio_fast.create_serial_connection(
        asyncio.get_running_loop(),
        lambda: link,
        device,
        baudrate=baudrate,
        bytesize=bytesize,
        parity=parity,
        stopbits=stopbits,
        rtscts=rtscts,
        xonxoff=xonxoff,
    )
    link.transport = transport
    return link


async def wait_for_node(device: str, delay: float) -> None:
    """Sleep ``delay``, but if ``device`` is missing, wait until it exists instead (checked every
    0.25 s) and return as soon as it does."""
    if node_present(device):
        await asyncio.sleep(delay)
        return
    # polling at 4 Hz costs nothing measurable and needs no udev/inotify access
    while not node_present(device):  # noqa: ASYNC110
        await asyncio.sleep(HOTPLUG_CHECK_S)


class SerialSource(LineSource):
    """NMEA lines from a serial port (RS-232/RS-422 adapter, USB-serial, pty)."""

    kind = "serial"

    def __init__(
        self,
        name: str,
        role: Role | None,
        sink: Sink,
        *,
        device: str,
        baudrate: int = 4800,
        bytesize: int = 8,
        parity: Parity = "N",
        stopbits: float = 1,
        rtscts: bool = False,
        xonxoff: bool = False,
        **kw: Any,
    ) -> None:
        super().__init__(name, role, sink, **kw)
        self.device = device
        self.serial_kw: dict[str, Any] = {
            "baudrate": baudrate,
            "bytesize": bytesize,
            "parity": parity,
            "stopbits": stopbits,
            "rtscts": rtscts,
            "xonxoff": xonxoff,
        }
        self._health.detail.update(
            {"device": device, "settings": f"{baudrate} {bytesize}{parity}{stopbits:g}"}
        )

    async def _open(self) -> Link:
        return await open_serial(self.device, **self.serial_kw)

    async def _wait_retry(self, delay: float) -> None:
        await wait_for_node(self.device, delay)


# ------------------------------------------------------------------------------------------------
# the kind


class SerialSourceConfig(SourceBase, SerialParams):
    kind: Literal["serial"]
    device: str = Field(min_length=1)
    rtscts: bool = False
    xonxoff: bool = False


def _from_config(cfg: SerialSourceConfig, sink: Sink, overrides: Mapping[str, Any]) -> SerialSource:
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
        **(line_options(cfg) | dict(overrides)),
    )


DRIVER = Driver("serial", SerialSourceConfig, _from_config, writable=True)
