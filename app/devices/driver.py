"""What a device kind declares: its name, its configuration model and how to build it.

Like a gpsd driver (a ``struct gps_type_t`` naming the type and its hooks, listed once in the
driver array), each source kind is one :class:`Driver` value at the bottom of its module, and
:data:`app.devices.factory.DRIVERS` lists them. Everything that needs "every kind" reads that
table: the factory (``build_source``), the configuration's ``[[sources]]`` union and its list of
kinds in error messages (``app/config.py``), and which kinds an output may write back to.

A new device is one file and one table line: docs/devices.md "Adding a device" has the
checklist, and ``app/devices/_template.py`` a complete, minimal driver to copy.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Generic, Protocol, TypeVar, get_args

from pydantic import Field

from app.configbase import NAME_PATTERN, Role, StrictModel
from app.devices.base import Sink, Source


class SourceBase(StrictModel):
    """The keys every ``[[sources]]`` entry has. A kind's model adds ``kind: Literal["..."]``
    (the discriminator) and its own keys."""

    if TYPE_CHECKING:
        kind: str  # declared by each kind's model as a Literal; the union's discriminator

    name: str = Field(pattern=NAME_PATTERN)
    role: Role
    allow_no_checksum: bool = False
    max_len: int = Field(256, ge=16, le=4096)  # app.nmea.framing.DEFAULT_MAX_LEN
    no_data_timeout_s: float = Field(10.0, ge=0, le=3600)  # 0 = never recycle a silent link


def line_options(cfg: SourceBase) -> dict[str, Any]:
    """The constructor options of a line source (app.devices.base.LineSource) from its entry."""
    return {
        "allow_no_checksum": cfg.allow_no_checksum,
        "max_len": cfg.max_len,
        "no_data_timeout_s": cfg.no_data_timeout_s,
    }


C = TypeVar("C", bound=SourceBase)
C_contra = TypeVar("C_contra", bound=SourceBase, contravariant=True)


class FromConfig(Protocol[C_contra]):
    """Builds the source of one entry; ``overrides`` go to its constructor (``backoff=``,
    ``clock=`` in tests) and win over what the entry says."""

    def __call__(self, cfg: C_contra, sink: Sink, overrides: Mapping[str, Any], /) -> Source: ...


@dataclass(frozen=True)
class Driver(Generic[C]):
    """One source kind."""

    kind: str  # the ``kind`` key of its [[sources]] entries
    config: type[C]  # the entry's model; its ``kind`` field is ``Literal[kind]``
    from_config: FromConfig[C]
    writable: bool  # an output may write the heading back over it (``to_acu``)

    def __post_init__(self) -> None:
        field = self.config.model_fields.get("kind")
        if field is None or get_args(field.annotation) != (self.kind,):
            raise TypeError(
                f"{self.config.__name__}.kind must be Literal[{self.kind!r}] for driver "
                f"{self.kind!r}"
            )
