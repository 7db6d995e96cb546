"""ACUs that publish their pointing over SNMP: the ``snmp`` source kind (its configuration and
its line in the driver table).

The models (which OID carries which ``$PSATS`` field, read how) are app/devices/snmp_model.py;
the poller is app/devices/snmp.py. The kind is declared here, with the models its configuration
is checked against, rather than in snmp.py, so that reading a configuration does not import
pysnmp: the source (and pysnmp) is imported only when an snmp source is built. Neither of those
modules imports this one.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Literal

from pydantic import Field, field_validator, model_validator

from app.configbase import Port, Role
from app.devices.driver import Driver, SourceBase
from app.devices.snmp_model import ModelError, load_model

if TYPE_CHECKING:
    from app.devices.base import Sink
    from app.devices.snmp import SnmpSource


class SnmpSourceConfig(SourceBase):
    """An ACU behind an SNMP agent (app/devices/snmp.py, docs/devices.md "SNMP ACUs")."""

    kind: Literal["snmp"]
    role: Role = "acu"
    host: str = Field(min_length=1)
    port: Port = 161
    version: Literal["1", "2c"] = "2c"
    community: str = Field("public", min_length=1, max_length=64)
    write_community: str | None = Field(None, min_length=1, max_length=64)
    model: str = Field("playpen", min_length=1)  # a built-in model name, or a .toml path
    oids: dict[str, str] = Field(default_factory=dict)  # field -> OID, over the model's
    poll_hz: float = Field(1.0, gt=0, le=10)
    timeout_s: float = Field(1.0, gt=0, le=10)
    lock_threshold: float | None = None  # only for a model without a lock OID

    @field_validator("role")
    @classmethod
    def _role(cls, v: Role) -> Role:
        if v != "acu":
            raise ValueError("an snmp source is an acu")
        return v

    @model_validator(mode="after")
    def _model(self) -> SnmpSourceConfig:
        try:
            m = load_model(self.model).with_oids(self.oids)
        except ModelError as e:
            raise ValueError(str(e)) from None
        if "lock" not in m.fields and self.lock_threshold is None:
            raise ValueError(f"model {m.name!r} has no lock OID: give lock_threshold")
        return self


def _from_config(cfg: SnmpSourceConfig, sink: Sink, overrides: Mapping[str, Any]) -> SnmpSource:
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
        **({"no_data_timeout_s": cfg.no_data_timeout_s} | dict(overrides)),
    )


DRIVER = Driver("snmp", SnmpSourceConfig, _from_config, writable=True)
