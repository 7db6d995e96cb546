"""REST API: the learned compass deviation curve (read) and its reset (operate).

- ``GET /api/v1/deviation`` (read): the curve's coefficients A..E, residual rms and standard
  error, quality (good / poor / insufficient) with its reason, the samples in use with their
  residuals, the curve sampled every ``step_deg`` (default 5°) with its uncertainty, and the
  estimated correction in force, if any.
- ``POST /api/v1/deviation/reset`` (operate) ``{"reason": "..."}``: the compass was moved or
  replaced, so every current sample is excluded from the fit (recorded as the operator action
  ``deviation_reset``); estimates stop until new satellite-verified corrections cover enough
  headings again.

Sign convention: the curve models the correction (true heading − compass heading) as a
function of the compass heading; see app/engine/deviation.py.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from pydantic import BaseModel, ConfigDict, Field, field_validator

from app.api.wire import wired
from app.faces.security import Operate, Read, remote_of
from app.runtime.protocol import Service, service_of

router = APIRouter(prefix="/api/v1")


class ResetBody(BaseModel):
    model_config = ConfigDict(extra="forbid")

    reason: str = Field(min_length=1, max_length=500, description="why: compass moved, replaced")

    @field_validator("reason")
    @classmethod
    def _not_blank(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("reason must not be blank")
        return v.strip()


def _rt(request: Request) -> Service:
    return service_of(request)


@router.get("/deviation", summary="The learned compass deviation curve, its samples and quality")
def get_deviation(
    request: Request,
    _: Read,
    step_deg: Annotated[float, Query(ge=1.0, le=90.0)] = 5.0,
) -> dict[str, Any]:
    result = _rt(request).deviation(step_deg)
    return wired(result)


@router.post(
    "/deviation/reset",
    summary="Exclude every deviation sample (the compass was moved or replaced)",
)
async def reset_deviation(request: Request, body: ResetBody, p: Operate) -> dict[str, Any]:
    result = await _rt(request).deviation_reset(
        body.reason, p.name, remote_of(request), role=p.role
    )
    return wired(result)
