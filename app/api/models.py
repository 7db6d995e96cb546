"""The API's response models: what /openapi.json promises, one class per shape.

These document the answers (the routes still build them as dicts from the runtime, and
app/api/wire.py applies the times-and-numbers rule); tests/api/test_api_schemathesis.py checks
every answer of a real server against them. Every model allows fields it does not name
(``additionalProperties``): a new optional field is an allowed addition to the contract, and a
reader must ignore what it does not know.

Times are ISO 8601 UTC strings with milliseconds and ``Z`` unless a field says UNIX seconds.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

Mode = Literal["A", "E", "M", "V"]
IsoTime = str  # ISO 8601 UTC, milliseconds and Z: 2026-12-12T05:41:22.123Z


class _Model(BaseModel):
    model_config = ConfigDict(extra="allow")


def response_models() -> list[type[BaseModel]]:
    """Every model of this module, in the order they are defined (the contract's schemas)."""
    return [
        cls
        for cls in globals().values()
        if isinstance(cls, type) and issubclass(cls, _Model) and cls is not _Model
    ]


# ------------------------------------------------------------------------------------ errors


class FieldError(_Model):
    field: str = Field(description="the input that is wrong: `value_deg`, `items.3.time`, …")
    message: str


class Error(_Model):
    """Every error the API answers, whatever the status."""

    error: str = Field(
        description="unauthorized, forbidden, csrf, not_found, method_not_allowed, conflict, "
        "invalid, unavailable"
    )
    detail: str = Field(description="what went wrong, in words")
    field: str | None = Field(default=None, description="the input at fault (422)")
    errors: list[FieldError] | None = Field(
        default=None, description="every problem found in the input (422 from validation)"
    )


ERROR_DESCRIPTIONS: dict[int, str] = {
    401: "No or unknown credentials (`WWW-Authenticate: Bearer`)",
    403: "The scope or role is too low, or a session request without its CSRF token",
    404: "Not found (an unknown id, or the demo controls outside simulate mode)",
    409: "The action does not fit the state",
    422: "Bad input: `field` names it and `errors` lists every problem",
    503: "The store failed: for an action, carried out but not recorded, so not acknowledged",
}


# ------------------------------------------------------------------------------------ heading


class HeadingPosition(_Model):
    lat: float
    lon: float
    alt_m: float | None
    sog_kn: float | None
    age_s: float = Field(description="seconds since the GPS fix")


class Heading(_Model):
    """The corrected heading as sent now. Mode V carries null values, never a guess."""

    time: IsoTime | None = Field(description="when the compass sample was taken")
    age_s: float | None = Field(description="seconds since `time`")
    heading_deg: float | None = Field(description="corrected heading, true, [0, 360)")
    heading_raw_deg: float | None = Field(description="the compass alone (true)")
    correction_deg: float | None
    mode: Mode = Field(
        description="A satellite-verified, E estimated or held (use with uncertainty_deg), "
        "M manual (the operator's value), V not valid (do not use)"
    )
    uncertainty_deg: float | None = Field(
        description="one standard deviation bounding the heading's error (docs/engine.md)"
    )
    correction_id: int | None
    state: str = Field(description="the procedure's step")
    position: HeadingPosition | None
    reason: str | None = Field(default=None, description="why this mode (a key)")
    reason_text: str | None = Field(default=None, description="why this mode, in words")
    since: IsoTime | None = Field(default=None, description="held or estimated since")


# ------------------------------------------------------------------------------------ status


class Window(_Model):
    fill: int
    size: int


class Results(_Model):
    count: int
    needed: int
    values_deg: list[float]


class Blocking(_Model):
    gate: str
    reason: str | None


class Acu(_Model):
    t: IsoTime | None
    mode: str | None
    locked: bool | None
    sat_id: str | None
    sat_lon_deg: float | None
    pointing_deg: float | None
    elevation_deg: float | None
    signal: float | None
    age_s: float | None


class Compass(_Model):
    kind: str | None
    t: IsoTime | None
    variation_deg: float | None
    variation_source: str | None
    variation_uncertainty_deg: float | None
    invalid_reason: str | None


class Position(_Model):
    t: IsoTime | None
    lat: float
    lon: float
    alt_m: float | None
    sog_kn: float | None


class Satellite(_Model):
    name: str
    lon_deg: float
    ids: list[str]


class Alarm(_Model):
    alarm: str = Field(description="the key to acknowledge it with")
    t: IsoTime | None
    message: str
    latched: bool
    acknowledged: bool
    acknowledged_by: str | None


class SourceHealth(_Model):
    name: str
    role: str
    kind: str
    state: str
    since: IsoTime | None
    last_sentence_t: IsoTime | None
    rate_per_s: float
    accepted: int
    rejected_total: int
    last_error: str | None
    last_error_t: IsoTime | None


class OutputHealth(_Model):
    name: str
    transport: str
    sentences: list[str]
    talker: str
    rate_hz: float
    sent_sentences: int
    sent_headings: int
    last_sent: IsoTime | None
    last_mode: Mode | None
    errors: int
    last_error: str | None


class StoreHealth(_Model):
    ok: bool
    pending_writes: int
    failures: int
    last_error: str | None
    last_error_t: IsoTime | None


class Status(_Model):
    """The procedure, its evidence and the health of every part."""

    state: str
    step: str = Field(description="the step in words")
    window: Window
    results: Results
    blocking: Blocking | None
    gate_counts: dict[str, int]
    reference_az_deg: float | None
    pointing_az_deg: float | None
    expected_elevation_deg: float | None
    heading: Heading
    applied: dict[str, Any] | None
    acu: Acu | None
    compass: Compass
    position: Position | None
    satellite: Satellite
    method: str
    approval: str
    deployment: int
    proposal: dict[str, Any] | None
    alarms: list[Alarm]
    counts: dict[str, int]
    rejected_by_reason: dict[str, int]
    deviation: dict[str, Any] | None
    attitude: dict[str, Any] | None
    sources: dict[str, SourceHealth]
    outputs: dict[str, OutputHealth]
    store: StoreHealth
    engine_errors: int
    mqtt: dict[str, Any] | None
    simulate: dict[str, Any] | None


# ------------------------------------------------------------------------------------ lists


class Correction(_Model):
    """A proposal or correction with every input and its fate. `t`, `decided_at`,
    `created_at` are UNIX seconds with their ISO twins `…_iso`."""

    id: int
    t: float
    t_iso: IsoTime
    value_deg: float
    status: Literal["proposed", "applied", "rejected", "superseded"]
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
    results: list[dict[str, Any]]
    decided_by: str | None
    decided_at: float | None
    decision_reason: str | None


class CorrectionList(_Model):
    items: list[Correction]
    total: int


class Action(_Model):
    """One operator action of the audit trail. `t` is UNIX seconds, `t_iso` its ISO twin."""

    id: int
    t: float
    t_iso: IsoTime
    author: str
    role: str | None = Field(description="viewer, operator or admin (a token: its scope's role)")
    action: str
    target_id: int | str | None = Field(description="the correction id or alarm key acted on")
    value: float | str | dict[str, Any] | list[Any] | None = Field(
        description="what was set: a correction, or the changes (settings, simulator controls)"
    )
    reason: str | None
    remote_addr: str | None


class ActionList(_Model):
    items: list[Action]
    total: int


class ActionAnswer(_Model):
    """The answer to an action, sent once it is durably recorded."""

    action: Action
    heading: Heading
    status: Status


class SatelliteEntry(_Model):
    name: str
    lon_deg: float
    ids: list[str]


class Settings(_Model):
    satellite: Satellite
    method: str
    approval: str
    thresholds: dict[str, float | int | bool | None]


class Health(_Model):
    status: Literal["ok"]


class Ready(_Model):
    ready: bool
    engine: bool
    store: StoreHealth


class Bearing(_Model):
    """A radar bearing made true: `true_deg = wrap360(heading_deg + relative_deg)`; null with
    mode V (never a guess)."""

    true_deg: float | None
    heading_deg: float | None
    heading_time: IsoTime | None
    heading_source: str | None
    correction_id: int | None
    correction_deg: float | None
    mode: Mode
    uncertainty_deg: float | None
    relative_deg: float
    time: IsoTime | None


class BearingBatch(_Model):
    items: list[Bearing]
    count: int


# ------------------------------------------------------------------------------------ field work


class SurveyRow(_Model):
    """One equipment state of a survey: its newest reading, and its shift from the baseline."""

    state: str
    baseline: bool
    recorded: bool
    reading_id: int | None
    samples: int | None
    mean_deg: float | None = Field(description="circular mean of the raw compass")
    std_deg: float | None
    max_dev_deg: float | None
    started_at: IsoTime | None
    ended_at: IsoTime | None
    recorded_by: str | None
    shift_deg: float | None = Field(description="mean against the baseline state's mean")
    exceeds: bool = Field(description="the shift is larger than the survey's threshold")


class SurveyReport(_Model):
    baseline: str
    rows: list[SurveyRow]
    max_error_deg: float | None
    worst_state: str | None
    missing: list[str]
    complete: bool
    verdict: str = Field(description="incomplete, keep or relocate")
    recommendation: str


class SurveyReading(_Model):
    """A stored recording. `started_at`, `ended_at`, `created_at` are UNIX seconds, with ISO
    twins."""

    id: int
    survey_id: int
    state: str
    started_at: float
    ended_at: float
    started_at_iso: IsoTime
    ended_at_iso: IsoTime
    samples: int
    mean_deg: float | None
    std_deg: float | None
    max_dev_deg: float | None
    recorded_by: str
    created_at: float
    created_at_iso: IsoTime


class Recording(_Model):
    """The recording under way (answers at once; the reading is stored at its end)."""

    survey_id: int
    position: str
    state: str
    started_at: IsoTime
    ends_at: IsoTime
    duration_s: float
    elapsed_s: float
    samples: int
    mean_deg: float | None
    std_deg: float | None
    by: str


class Survey(_Model):
    """An installation survey of one mounting position. `created_at`, `finished_at` are UNIX
    seconds, with ISO twins."""

    id: int
    position: str
    states: list[str]
    duration_s: float
    threshold_deg: float
    note: str | None
    status: str = Field(description="open or finished")
    created_by: str
    created_at: float
    created_at_iso: IsoTime
    finished_by: str | None
    finished_at: float | None
    finished_at_iso: IsoTime | None
    report: SurveyReport
    readings: list[SurveyReading]
    recording: Recording | None
    last_recording_error: str | None


class SurveyList(_Model):
    items: list[Survey]
    total: int


class VerificationEntry(_Model):
    """One radar bearing to the target. `t`, `created_at` are UNIX seconds, with ISO twins."""

    id: int
    verification_id: int
    t: float
    t_iso: IsoTime
    relative_deg: float
    heading_deg: float | None
    heading_raw_deg: float | None
    average_s: float
    samples: int
    correction_deg: float | None
    correction_id: int | None
    mode: Mode
    uncertainty_deg: float | None
    true_deg: float | None
    known_az_deg: float | None
    error_deg: float | None = Field(description="true bearing − the target's known azimuth")
    compass_error_deg: float | None = Field(description="the same with the bare compass")
    lat: float | None
    lon: float | None
    distance_m: float | None
    note: str | None
    recorded_by: str
    created_at: float
    created_at_iso: IsoTime
    excluded: bool
    excluded_reason: str | None
    short_range: bool


class VerificationSummary(_Model):
    entries: int
    used: int
    excluded: int
    headings: int
    max_abs_error_deg: float | None
    rms_error_deg: float | None
    mean_error_deg: float | None
    compass_max_abs_error_deg: float | None
    compass_rms_error_deg: float | None
    compass_mean_error_deg: float | None
    published_max_error_deg: float
    published_compass_error_deg: float
    within_published: bool | None
    verdict: str
    summary: str


class Verification(_Model):
    """A target verification. `created_at`, `finished_at` are UNIX seconds, with ISO twins."""

    id: int
    target: str
    azimuth_deg: float | None
    target_lat: float | None
    target_lon: float | None
    note: str | None
    status: str
    created_by: str
    created_at: float
    created_at_iso: IsoTime
    finished_by: str | None
    finished_at: float | None
    finished_at_iso: IsoTime | None
    by_position: bool
    entries: list[VerificationEntry]
    summary: VerificationSummary


class VerificationList(_Model):
    items: list[Verification]
    total: int


# ------------------------------------------------------------------------------------ deviation


class DeviationLimits(_Model):
    min_samples: int
    min_quadrants: int
    max_condition: float
    max_rms_deg: float
    min_headings: int


class DeviationSample(_Model):
    """A satellite-verified correction at a compass heading. `t` is UNIX seconds (`t_iso`)."""

    id: int
    t: float
    t_iso: IsoTime
    compass_deg: float
    correction_deg: float
    predicted_deg: float | None
    residual_deg: float | None
    deployment_id: str | None
    proposal_id: int | None


class DeviationPoint(_Model):
    compass_deg: float
    correction_deg: float
    uncertainty_deg: float | None = None
    interval_deg: float | None = None


class Deviation(_Model):
    """The learned deviation curve: correction = true − compass heading, as a function of the
    compass heading (docs/deviation.md)."""

    quality: str = Field(description="good, poor or insufficient")
    reason: str | None
    n: int
    quadrants: int
    condition: float | None
    coefficients: dict[str, float] | None = Field(description="A, B, C, D, E")
    rms_deg: float | None
    sigma_deg: float | None
    headings: int
    dof: int
    model: str
    sign_convention: str
    max_age_days: float
    limits: DeviationLimits
    samples: list[DeviationSample]
    curve: list[DeviationPoint]
    estimate_in_force: dict[str, Any] | None


class DeviationReset(_Model):
    action: Action
    excluded: int = Field(description="samples left out of the fit")
    deviation: Deviation
