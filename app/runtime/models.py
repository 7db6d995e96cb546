"""The shapes the service answers with: typed dictionaries, one per answer.

They are ``TypedDict`` s, not classes with behaviour: what the faces get is exactly what goes on
the wire (app/api/wire.py rounds the numbers and writes the times; docs/api.md and
app/api/models.py document them), built without a copy on the hot path (a heading per compass
sample per stream client), and a face that reads a key the service does not give fails the
type check. The parts the engine reports as its own snapshot (the ACU, the compass, the
position, the counts) stay the engine's dictionaries (``Snapshot``).
"""

from __future__ import annotations

from typing import Any, Literal, TypeAlias, TypedDict

Mode: TypeAlias = Literal["A", "E", "M", "V"]
Snapshot: TypeAlias = dict[str, Any]  # a part of the engine's snapshot, as the engine gives it
Row: TypeAlias = dict[str, Any]  # a stored row: its dataclass's fields and ``<time>_iso``


class HeadingPosition(TypedDict):
    lat: float
    lon: float
    alt_m: float | None
    sog_kn: float | None
    age_s: float


class Heading(TypedDict):
    """The corrected heading as sent now (``GET /heading``, the stream's ``heading``)."""

    time: str | None
    age_s: float | None
    heading_deg: float | None
    heading_raw_deg: float | None
    correction_deg: float | None
    mode: str
    uncertainty_deg: float | None
    correction_id: int | None
    state: str
    position: HeadingPosition | None
    reason: str | None
    reason_text: str
    since: str | None


class Window(TypedDict):
    fill: int
    size: int


class Results(TypedDict):
    count: int
    needed: int
    values_deg: list[float]


class Blocking(TypedDict):
    gate: str
    reason: str | None


class StoreHealth(TypedDict):
    ok: bool
    pending_writes: int
    failures: int
    last_error: str | None
    last_error_t: str | None


class Simulate(TypedDict):
    scenario: str | None
    truth: Snapshot
    arrive_at: float | None  # when (wall clock, epoch s) a drive arrives; None parked


class Status(TypedDict):
    """The procedure, the gates and the health of every part (``GET /status``)."""

    state: str
    step: str
    window: Window
    results: Results
    blocking: Blocking | None
    gate_counts: dict[str, int]
    reference_az_deg: float | None
    pointing_az_deg: float | None
    expected_elevation_deg: float | None
    heading: Heading
    applied: Snapshot | None
    acu: Snapshot | None
    compass: Snapshot | None
    position: Snapshot | None
    satellite: Snapshot
    method: str
    approval: str
    deployment: Any
    proposal: Snapshot | None
    alarms: list[Snapshot]
    counts: dict[str, int]
    rejected_by_reason: dict[str, int]
    deviation: Snapshot | None
    attitude: Snapshot | None
    sources: dict[str, Snapshot]
    outputs: dict[str, Snapshot]
    store: StoreHealth
    engine_errors: int
    mqtt: Snapshot | None
    simulate: Simulate | None


class Ready(TypedDict):
    engine: bool
    store: StoreHealth


class Page(TypedDict):
    """A page of stored rows, newest first, and how many there are in all."""

    items: list[Row]
    total: int


class ActionAnswer(TypedDict):
    """An operator action carried out and recorded: its record, and the picture after it."""

    action: Row
    heading: Heading
    status: Status


class Settings(TypedDict):
    satellite: Snapshot
    method: str
    approval: str
    thresholds: dict[str, Any]


class SimAnswer(TypedDict):
    ok: bool
    result: Any
    truth: Snapshot


class DeviationSampleView(TypedDict):
    id: int
    t: float
    t_iso: str | None
    compass_deg: float
    correction_deg: float
    predicted_deg: float | None
    residual_deg: float | None
    deployment_id: str | None
    proposal_id: int | None


class DeviationLimits(TypedDict):
    min_samples: int
    min_quadrants: int
    max_condition: float
    max_rms_deg: float
    min_headings: int


class Deviation(TypedDict):
    """The learned deviation curve (``GET /deviation``): the fit's own fields (quality, reason,
    n, quadrants, condition, coefficients, rms_deg, sigma_deg, headings, dof), then these."""

    quality: str
    reason: str | None
    n: int
    quadrants: int
    condition: float | None
    coefficients: dict[str, float] | None
    rms_deg: float | None
    sigma_deg: float | None
    headings: int
    dof: int
    model: str
    sign_convention: str
    max_age_days: float
    limits: DeviationLimits
    samples: list[DeviationSampleView]
    curve: list[Snapshot]
    estimate_in_force: Snapshot | None


class DeviationReset(TypedDict):
    action: Row
    excluded: int
    deviation: Deviation
