"""The building blocks every configuration section is made of (pydantic only, no I/O).

``app/config.py`` assembles the whole configuration; each device kind declares its own section
model in its module (``app/devices/driver.py``, docs/devices.md "Adding a device"). Both build
on the pieces here, so that a device module never imports ``app.config`` (which imports the
device table) and the two cannot form an import cycle.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

Role = Literal["compass", "gps", "acu"]
Port = Annotated[int, Field(ge=0, le=65535)]
STANDARD_BAUDRATES = (
    300, 600, 1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600,
)  # fmt: skip
NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,39}$"  # a source's or an output's name


class StrictModel(BaseModel):
    """A configuration section: unknown keys are errors, values are frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True)


def check_baudrate(v: int) -> int:
    if v not in STANDARD_BAUDRATES:
        raise ValueError(
            f"{v} is not a standard baud rate ({', '.join(map(str, STANDARD_BAUDRATES))})"
        )
    return v


def check_stopbits(v: float) -> float:
    if v not in (1, 1.5, 2):
        raise ValueError(f"{v:g} stop bits: must be 1, 1.5 or 2")
    return v


class SerialParams(StrictModel):
    """The serial line settings a serial device (source or output) shares."""

    baudrate: int = 4800
    bytesize: Literal[5, 6, 7, 8] = 8
    parity: Literal["N", "E", "O", "M", "S"] = "N"
    stopbits: float = 1

    @field_validator("baudrate")
    @classmethod
    def _baud(cls, v: int) -> int:
        return check_baudrate(v)

    @field_validator("stopbits")
    @classmethod
    def _stop(cls, v: float) -> float:
        return check_stopbits(v)
