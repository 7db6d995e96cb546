"""REST API v1: field work — the bearing service for fire control, installation surveys and
target verifications (app/fieldwork/; docs/fieldwork.md, docs/api.md).

Authorisation: asking for a bearing needs only `read`. It changes nothing — it is arithmetic
on the heading that every `read` client already gets from /heading and /stream — so a
fire-control integration runs on a read token and cannot, if it is compromised or buggy,
accept, override or clear a correction. Surveys and verifications are looked at with `read`
and run (started, recorded, finished) with `operate`.
"""

from __future__ import annotations

from collections.abc import Awaitable
from datetime import UTC, datetime
from typing import Annotated, Any

from fastapi import APIRouter, Path, Query, Request
from fastapi.responses import Response
from pydantic import BaseModel, ConfigDict, Field

from app.api.wire import wired
from app.errors import Unavailable
from app.faces.downloads import csv_download
from app.faces.security import Operate, Principal, Read, When, remote_of
from app.fieldwork import (
    BATCH_MAX,
    DEFAULT_AVERAGE_S,
    MAX_AVERAGE_S,
    MAX_DURATION_S,
    MAX_NAME,
    MAX_NOTE,
    MAX_STATES,
    FieldWork,
)
from app.runtime.protocol import service_of

router = APIRouter(prefix="/api/v1")


MAX_ID = 2**53
Id = Annotated[int, Path(ge=1, le=MAX_ID)]
Limit = Annotated[int, Query(ge=1, le=1000)]
Offset = Annotated[int, Query(ge=0, le=10_000_000)]

Relative = Annotated[
    float,
    Field(ge=-180.0, lt=360.0, allow_inf_nan=False, description="degrees clockwise from the bow"),
]
Note = Annotated[str | None, Field(default=None, max_length=MAX_NOTE)]


def _fw(request: Request) -> FieldWork:
    fw = service_of(request).fieldwork
    if fw is None:
        raise Unavailable("the runtime is not running")
    return fw


def _by(request: Request, p: Principal) -> dict[str, Any]:
    """Who does it: the audit fields every field-work change takes."""
    return {"author": p.name, "remote": remote_of(request), "role": p.role}


async def _answer(call: Awaitable[Any]) -> dict[str, Any]:
    """A field-work call's answer (a JSON object), by the API's times-and-numbers rule."""
    result: dict[str, Any] = await call
    return wired(result)


def _epoch(t: datetime | None) -> float | None:
    """UNIX seconds; a time without a zone is UTC, like every time in this API."""
    if t is None:
        return None
    return (t if t.tzinfo is not None else t.replace(tzinfo=UTC)).timestamp()


# ------------------------------------------------------------------------------------ bodies


class _Body(BaseModel):
    # strict: a number is a JSON number (not `true`, not "1"); 422 names the field
    model_config = ConfigDict(extra="forbid", strict=True)


class BearingBody(_Body):
    relative_deg: Relative
    time: When | None = Field(
        default=None,
        description="ISO 8601 (UTC without a zone): use the heading at that time, from the "
        "last 60 s; absent: the heading sent now",
    )


class BatchBody(_Body):
    items: list[BearingBody] = Field(min_length=1, max_length=BATCH_MAX)


class SurveyBody(_Body):
    position: str = Field(min_length=1, max_length=MAX_NAME, description="the mounting position")
    states: list[Annotated[str, Field(min_length=1, max_length=MAX_NAME)]] | None = Field(
        default=None,
        min_length=2,
        max_length=MAX_STATES,
        description="equipment states in order; the first is the baseline (default: compass "
        "only, radar power on, antenna rotating, radiating)",
    )
    duration_s: float | None = Field(
        default=None, ge=1.0, le=MAX_DURATION_S, allow_inf_nan=False, description="default 60"
    )
    threshold_deg: float | None = Field(
        default=None, gt=0.0, le=45.0, allow_inf_nan=False, description="default 1"
    )
    note: Note = None


class RecordBody(_Body):
    state: str = Field(min_length=1, max_length=MAX_NAME)
    duration_s: float | None = Field(default=None, ge=1.0, le=MAX_DURATION_S, allow_inf_nan=False)


class VerificationBody(_Body):
    target: str = Field(min_length=1, max_length=MAX_NAME)
    azimuth_deg: float | None = Field(
        default=None, ge=0.0, lt=360.0, allow_inf_nan=False, description="known true azimuth"
    )
    lat: float | None = Field(default=None, ge=-90.0, le=90.0, allow_inf_nan=False)
    lon: float | None = Field(default=None, ge=-180.0, le=180.0, allow_inf_nan=False)
    note: Note = None


class EntryBody(_Body):
    relative_deg: Relative
    time: When | None = Field(default=None, description="as for /bearing")
    average_s: float = Field(
        default=DEFAULT_AVERAGE_S,
        ge=0.0,
        le=MAX_AVERAGE_S,
        allow_inf_nan=False,
        description="average the heading over this long up to the time (0: the single heading)",
    )
    note: Note = None


class ExcludeBody(_Body):
    excluded: bool = True
    reason: Note = None


# ------------------------------------------------------------------------------------ bearing


@router.post("/bearing", summary="True bearing of a radar bearing (fire control; read scope)")
async def bearing(request: Request, body: BearingBody, _: Read) -> dict[str, Any]:
    """`true_deg = wrap360(heading_deg + relative_deg)`. Without a valid heading (mode V) the
    answer is 200 with `true_deg: null` and `mode: "V"`. A `time` outside the last 60 s is 422
    naming `time`. Async on purpose: it reads the heading history on the event loop."""
    result: dict[str, Any] = _fw(request).bearing(body.relative_deg, _epoch(body.time))
    return wired(result)


@router.post("/bearing/batch", summary=f"Up to {BATCH_MAX} bearings against one heading picture")
async def bearing_batch(request: Request, body: BatchBody, _: Read) -> dict[str, Any]:
    items = _fw(request).bearings([(i.relative_deg, _epoch(i.time)) for i in body.items])
    return wired({"items": items, "count": len(items)})


# ------------------------------------------------------------------------------------ surveys


@router.get("/surveys", summary="Installation surveys (one per mounting position), newest first")
async def list_surveys(
    request: Request, _: Read, limit: Limit = 50, offset: Offset = 0
) -> dict[str, Any]:
    return await _answer(_fw(request).surveys(limit=limit, offset=offset))


@router.post("/surveys", status_code=201, summary="Start a survey of a mounting position")
async def start_survey(request: Request, body: SurveyBody, p: Operate) -> dict[str, Any]:
    return await _answer(
        _fw(request).start_survey(
            body.position,
            states=body.states,
            duration_s=body.duration_s,
            threshold_deg=body.threshold_deg,
            note=body.note,
            **_by(request, p),
        )
    )


@router.get("/surveys.csv", summary="Every survey's table as CSV", response_class=Response)
async def surveys_csv(request: Request, _: Read) -> Response:
    return csv_download(await _fw(request).survey_csv(None), "surveys")


@router.get(
    "/surveys/{survey_id}.csv", summary="One survey's table as CSV", response_class=Response
)
async def survey_csv(request: Request, survey_id: Id, _: Read) -> Response:
    return csv_download(await _fw(request).survey_csv(survey_id), f"survey-{survey_id}")


@router.get("/surveys/{survey_id}", summary="A survey: its table, recommendation, recording")
async def get_survey(request: Request, survey_id: Id, _: Read) -> dict[str, Any]:
    return await _answer(_fw(request).survey(survey_id))


@router.post(
    "/surveys/{survey_id}/record",
    status_code=202,
    summary="Record an equipment state now (answers at once; the reading is stored at the end)",
)
async def record_state(
    request: Request, survey_id: Id, body: RecordBody, p: Operate
) -> dict[str, Any]:
    return await _answer(
        _fw(request).record(
            survey_id,
            body.state,
            duration_s=body.duration_s,
            **_by(request, p),
        )
    )


@router.post("/surveys/{survey_id}/finish", summary="Finish a survey (no more recordings)")
async def finish_survey(request: Request, survey_id: Id, p: Operate) -> dict[str, Any]:
    return await _answer(_fw(request).finish_survey(survey_id, **_by(request, p)))


# ------------------------------------------------------------------------------------ verifications


@router.get("/verifications", summary="Target verifications (field checks), newest first")
async def list_verifications(
    request: Request, _: Read, limit: Limit = 50, offset: Offset = 0
) -> dict[str, Any]:
    return await _answer(_fw(request).verifications(limit=limit, offset=offset))


@router.post("/verifications", status_code=201, summary="Start a verification against a target")
async def start_verification(
    request: Request, body: VerificationBody, p: Operate
) -> dict[str, Any]:
    return await _answer(
        _fw(request).start_verification(
            body.target,
            azimuth_deg=body.azimuth_deg,
            lat=body.lat,
            lon=body.lon,
            note=body.note,
            **_by(request, p),
        )
    )


@router.get(
    "/verifications/{verification_id}.csv",
    summary="A verification's entries as CSV",
    response_class=Response,
)
async def verification_csv(request: Request, verification_id: Id, _: Read) -> Response:
    text = await _fw(request).verification_csv(verification_id)
    return csv_download(text, f"verification-{verification_id}")


@router.get("/verifications/{verification_id}", summary="A verification: entries and summary")
async def get_verification(request: Request, verification_id: Id, _: Read) -> dict[str, Any]:
    return await _answer(_fw(request).verification(verification_id))


@router.post(
    "/verifications/{verification_id}/entries",
    status_code=201,
    summary="Enter the radar's relative bearing to the target (with the heading now or at time)",
)
async def add_entry(
    request: Request, verification_id: Id, body: EntryBody, p: Operate
) -> dict[str, Any]:
    return await _answer(
        _fw(request).add_entry(
            verification_id,
            body.relative_deg,
            at=_epoch(body.time),
            average_s=body.average_s,
            note=body.note,
            **_by(request, p),
        )
    )


@router.post(
    "/verifications/{verification_id}/entries/{entry_id}/exclude",
    summary="Leave an entry out of the summary (or put it back with excluded: false)",
)
async def exclude_entry(
    request: Request, verification_id: Id, entry_id: Id, body: ExcludeBody, p: Operate
) -> dict[str, Any]:
    return await _answer(
        _fw(request).exclude_entry(
            verification_id,
            entry_id,
            body.excluded,
            reason=body.reason,
            **_by(request, p),
        )
    )


@router.post("/verifications/{verification_id}/finish", summary="Finish a verification")
async def finish_verification(request: Request, verification_id: Id, p: Operate) -> dict[str, Any]:
    return await _answer(_fw(request).finish_verification(verification_id, **_by(request, p)))
