"""The store's rows as frozen dataclasses, and their construction from `sqlite3.Row`."""

from __future__ import annotations

import json
import sqlite3
from dataclasses import dataclass
from typing import Any, Final, Literal, cast

ProposalStatus = Literal["proposed", "applied", "rejected", "superseded"]
Role = Literal["viewer", "operator", "admin"]
Scope = Literal["read", "operate", "admin"]
PROPOSAL_STATUSES: Final = ("proposed", "applied", "rejected", "superseded")


def loads_json(text: str | None) -> Any:
    """A JSON column's value; None for NULL or (never written by the store) bad JSON."""
    if text is None:
        return None
    try:
        return json.loads(text)
    except ValueError:
        return None


@dataclass(frozen=True, slots=True)
class Proposal:
    id: int
    t: float
    value_deg: float
    status: ProposalStatus
    reason: str | None
    ref_az_deg: float | None
    pointing_az_deg: float | None
    compass_deg: float | None
    lat: float | None
    lon: float | None
    alt_m: float | None
    satellite_name: str | None
    satellite_lon_deg: float | None
    method: str | None
    results: list[Any]
    deployment_id: str | None
    decided_by: str | None
    decided_at: float | None
    decision_reason: str | None
    created_at: float
    # the engine's full inputs (spread and uncertainty too); None for an override, an estimate
    # or a row written before schema version 3
    inputs: dict[str, Any] | None = None


@dataclass(frozen=True, slots=True)
class Action:
    id: int
    t: float
    author: str
    role: str | None
    action: str
    target_id: str | None
    value: Any
    reason: str | None
    remote_addr: str | None


@dataclass(frozen=True, slots=True)
class Setting:
    key: str
    value: Any
    updated_by: str
    updated_at: float


@dataclass(frozen=True, slots=True)
class User:
    """A user as the rest of the program sees it; the password hash never leaves the store."""

    id: int
    name: str
    role: Role
    created_at: float
    created_by: str
    password_changed_at: float
    disabled: bool
    disabled_at: float | None


@dataclass(frozen=True, slots=True)
class Token:
    """An API token's record; the plaintext is returned once by `create_token`, never stored."""

    id: int
    name: str
    scope: Scope
    created_at: float
    created_by: str
    last_used_at: float | None
    revoked_at: float | None
    revoked_by: str | None

    @property
    def revoked(self) -> bool:
        return self.revoked_at is not None


@dataclass(frozen=True, slots=True)
class DeviationSample:
    id: int
    t: float
    compass_deg: float
    correction_deg: float
    deployment_id: str | None
    proposal_id: int | None
    excluded: bool


@dataclass(frozen=True, slots=True)
class Alarm:
    id: int
    t: float
    kind: str
    message: str
    acknowledged_by: str | None
    acknowledged_at: float | None
    cleared_at: float | None = None  # its condition ended, acknowledged, or replaced
    cleared_by: str | None = None
    cleared_reason: str | None = None

    @property
    def open(self) -> bool:
        """Neither acknowledged nor cleared: what comes back after a restart."""
        return self.acknowledged_at is None and self.cleared_at is None


@dataclass(frozen=True, slots=True)
class AuditEntry:
    id: int
    t: float
    who: str
    what: str
    target: str | None
    detail: dict[str, Any]


@dataclass(frozen=True, slots=True)
class CorrectionInForce:
    """The correction the audit trail says is in force, and its provenance: who applied it,
    when, and the audit row that did (`Store.correction_in_force`)."""

    proposal: Proposal
    origin: Literal["satellite", "override", "estimated"]
    applied_by: str
    applied_at: float
    audit_id: int

    def provenance(self) -> dict[str, Any]:
        return {
            "correction_id": self.proposal.id,
            "value_deg": self.proposal.value_deg,
            "origin": self.origin,
            "applied_by": self.applied_by,
            "applied_at": self.applied_at,
            "audit_id": self.audit_id,
            "reason": self.proposal.decision_reason or self.proposal.reason,
        }


# --------------------------------------------------------------------------------------------
# from rows


def to_proposal(r: sqlite3.Row) -> Proposal:
    results = loads_json(r["results_json"])
    return Proposal(
        id=r["id"],
        t=r["t"],
        value_deg=r["value_deg"],
        status=cast(ProposalStatus, r["status"]),
        reason=r["reason"],
        ref_az_deg=r["ref_az_deg"],
        pointing_az_deg=r["pointing_az_deg"],
        compass_deg=r["compass_deg"],
        lat=r["lat"],
        lon=r["lon"],
        alt_m=r["alt_m"],
        satellite_name=r["satellite_name"],
        satellite_lon_deg=r["satellite_lon_deg"],
        method=r["method"],
        results=results if isinstance(results, list) else [],
        deployment_id=r["deployment_id"],
        decided_by=r["decided_by"],
        decided_at=r["decided_at"],
        decision_reason=r["decision_reason"],
        created_at=r["created_at"],
        inputs=_json_dict(r, "inputs_json"),
    )


def to_action(r: sqlite3.Row) -> Action:
    return Action(
        r["id"],
        r["t"],
        r["author"],
        r["role"],
        r["action"],
        r["target_id"],
        loads_json(r["value_json"]),
        r["reason"],
        r["remote_addr"],
    )


def to_user(r: sqlite3.Row) -> User:
    return User(
        r["id"],
        r["name"],
        cast(Role, r["role"]),
        r["created_at"],
        r["created_by"],
        r["password_changed_at"],
        bool(r["disabled"]),
        r["disabled_at"],
    )


@dataclass(frozen=True, slots=True)
class SessionRecord:
    """A console session as the store keeps it (the cookie's id itself is never stored)."""

    id: int
    user: str
    created_at: float
    expires_at: float
    remote: str | None
    ended_at: float | None
    ended_why: str | None


def to_session(r: sqlite3.Row, user: str) -> SessionRecord:
    return SessionRecord(
        r["id"], user, r["created_at"], r["expires_at"], r["remote"], r["ended_at"], r["ended_why"]
    )


def to_token(r: sqlite3.Row) -> Token:
    return Token(
        r["id"],
        r["name"],
        cast(Scope, r["scope"]),
        r["created_at"],
        r["created_by"],
        r["last_used_at"],
        r["revoked_at"],
        r["revoked_by"],
    )


def to_sample(r: sqlite3.Row) -> DeviationSample:
    return DeviationSample(
        r["id"],
        r["t"],
        r["compass_deg"],
        r["correction_deg"],
        r["deployment_id"],
        r["proposal_id"],
        bool(r["excluded"]),
    )


def to_alarm(r: sqlite3.Row) -> Alarm:
    keys = r.keys()
    return Alarm(
        r["id"],
        r["t"],
        r["kind"],
        r["message"],
        r["acknowledged_by"],
        r["acknowledged_at"],
        r["cleared_at"] if "cleared_at" in keys else None,
        r["cleared_by"] if "cleared_by" in keys else None,
        r["cleared_reason"] if "cleared_reason" in keys else None,
    )


def _json_dict(r: sqlite3.Row, col: str) -> dict[str, Any] | None:
    """A JSON object column, None when absent (an older schema), NULL or not an object."""
    keys = r.keys()
    if col not in keys:
        return None
    value = loads_json(r[col])
    return value if isinstance(value, dict) else None


def to_audit(r: sqlite3.Row) -> AuditEntry:
    detail = loads_json(r["detail_json"])
    return AuditEntry(
        r["id"],
        r["t"],
        r["who"],
        r["what"],
        r["target"],
        detail if isinstance(detail, dict) else {},
    )


# --------------------------------------------------------------------------------------------
# field work (installation surveys, target verifications; app/fieldwork/, docs/fieldwork.md)

FieldWorkStatus = Literal["open", "finished"]


@dataclass(frozen=True, slots=True)
class Survey:
    """A candidate compass mounting position, stepped through equipment states."""

    id: int
    position: str
    states: list[str]  # in order; the first is the baseline ("compass only")
    duration_s: float
    threshold_deg: float
    note: str | None
    status: FieldWorkStatus
    created_by: str
    created_at: float
    finished_by: str | None
    finished_at: float | None


@dataclass(frozen=True, slots=True)
class SurveyReading:
    """The raw compass statistics over one state's recording."""

    id: int
    survey_id: int
    state: str
    started_at: float
    ended_at: float
    samples: int
    mean_deg: float | None
    std_deg: float | None
    max_dev_deg: float | None
    recorded_by: str
    created_at: float


@dataclass(frozen=True, slots=True)
class Verification:
    """A fixed target: by known true azimuth, or by position (azimuth_deg None)."""

    id: int
    target: str
    azimuth_deg: float | None
    target_lat: float | None
    target_lon: float | None
    note: str | None
    status: FieldWorkStatus
    created_by: str
    created_at: float
    finished_by: str | None
    finished_at: float | None


@dataclass(frozen=True, slots=True)
class VerificationEntry:
    id: int
    verification_id: int
    t: float
    relative_deg: float
    heading_deg: float
    heading_raw_deg: float
    average_s: float
    samples: int
    correction_deg: float | None
    correction_id: int | None
    mode: str
    uncertainty_deg: float | None
    true_deg: float
    known_az_deg: float
    error_deg: float
    compass_error_deg: float
    lat: float | None
    lon: float | None
    distance_m: float | None
    note: str | None
    recorded_by: str
    created_at: float
    excluded: bool
    excluded_reason: str | None


def _columns(r: sqlite3.Row, names: dict[str, Any], *computed: str) -> dict[str, Any]:
    """The row's columns named as a field-work dataclass's fields, but the `computed` ones."""
    return {name: r[name] for name in names if name not in computed}


def to_survey(r: sqlite3.Row) -> Survey:
    states = loads_json(r["states_json"])
    return Survey(
        **_columns(r, Survey.__dataclass_fields__, "states"),
        states=[str(s) for s in states] if isinstance(states, list) else [],
    )


def to_survey_reading(r: sqlite3.Row) -> SurveyReading:
    return SurveyReading(**_columns(r, SurveyReading.__dataclass_fields__))


def to_verification(r: sqlite3.Row) -> Verification:
    return Verification(**_columns(r, Verification.__dataclass_fields__))


def to_verification_entry(r: sqlite3.Row) -> VerificationEntry:
    return VerificationEntry(
        **_columns(r, VerificationEntry.__dataclass_fields__, "excluded"),
        excluded=bool(r["excluded"]),
    )
