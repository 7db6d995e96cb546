"""The history page (``/history``): corrections or operator actions, filtered by
status and time, 25 to a page, two plots (the correction over time, the deviation
picture), and the CSV export of the same filter (``/history/{kind}.csv``, streamed).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any, Final
from urllib.parse import urlencode

from fastapi import APIRouter, Request
from fastapi.responses import Response
from markupsafe import Markup

from app import csvfile
from app.csvfile import CsvWriter
from app.faces.downloads import csv_stream
from app.faces.security import bounded_time
from app.runtime.models import Page, Row
from app.runtime.protocol import Service
from app.web import plots, views
from app.web.pages import Viewer, render_page, runtime_of, to_login

router = APIRouter(include_in_schema=False)

PAGE_SIZE: Final = 25
MAX_PAGE: Final = 10_000_000 // PAGE_SIZE  # the API's largest offset
PLOT_LIMIT: Final = 1000
CSV_CHUNK: Final = 500


def _parse_when(text: str | None) -> tuple[float | None, str]:
    """``2026-12-12T05:30`` (UTC, as a datetime-local field sends it) -> UNIX seconds; a time
    that does not parse, or lies outside 1970..9999, is no filter."""
    if not text or len(text) > 64:
        return None, ""
    try:
        dt = bounded_time(datetime.fromisoformat(text.strip().replace("Z", "+00:00")))
        if dt.tzinfo is None:
            dt = dt.replace(tzinfo=UTC)
        return dt.timestamp(), dt.astimezone(UTC).strftime("%Y-%m-%dT%H:%M")
    except (ValueError, OverflowError):
        return None, ""


@dataclass(frozen=True, slots=True)
class HistoryQuery:
    kind: str
    status: str | None
    since: float | None
    until: float | None
    since_text: str
    until_text: str
    page: int

    def query(self, **changes: Any) -> str:
        params = {
            "kind": self.kind,
            "status": self.status or "",
            "since": self.since_text,
            "until": self.until_text,
            "page": str(self.page),
        }
        params.update({k: str(v) for k, v in changes.items()})
        return urlencode({k: v for k, v in params.items() if v and not (k == "page" and v == "1")})


def _history_query(request: Request) -> HistoryQuery:
    q = request.query_params
    kind = q.get("kind", "corrections")
    kind = kind if kind in ("corrections", "actions") else "corrections"
    status = q.get("status") or None
    if status not in (None, "proposed", "applied", "rejected", "superseded"):
        status = None
    since, since_text = _parse_when(q.get("since"))
    until, until_text = _parse_when(q.get("until"))
    text = q.get("page", "1")
    # ASCII digits only, and a page SQLite can offset to (beyond the last page shows none)
    ok = text.isascii() and text.isdigit() and len(text) <= 9
    page = min(max(1, int(text)), MAX_PAGE) if ok else 1
    return HistoryQuery(kind, status, since, until, since_text, until_text, page)


def _items(got: Page) -> tuple[list[Row], int]:
    return list(got["items"]), got["total"]


def _is_manual(c: Mapping[str, Any]) -> bool:
    """An operator's override rather than a measured correction."""
    return c.get("method") in ("manual", "override") or (
        c.get("ref_az_deg") is None and c.get("decided_by") is not None
    )


def _plot_points(items: list[dict[str, Any]]) -> tuple[list[plots.Point], list[plots.Point]]:
    over_time, deviation = [], []
    for c in items:
        t, v = views.epoch(c.get("t")), views.num(c.get("value_deg"))
        if t is None or v is None:
            continue
        status = str(c.get("status") or "proposed")
        if _is_manual(c) and status == "applied":
            status = "manual"
        label = f"#{c.get('id')} {views.clock(c.get('t'))}  {v:+.2f}°  {views.status_word(c.get('status'))}"
        over_time.append(plots.Point(t, v, status, label))
        compass = views.num(c.get("compass_deg"))
        if compass is not None and not _is_manual(c):
            deviation.append(plots.Point(compass, v, status, label + f"  compass {compass:.1f}°"))
    return over_time, deviation


@router.get("/history")
def history(request: Request, me: Viewer) -> Response:
    if me is None:
        return to_login(request)
    rt = runtime_of(request)
    hq = _history_query(request)
    offset = (hq.page - 1) * PAGE_SIZE
    if hq.kind == "actions":
        items, total = _items(
            rt.actions(limit=PAGE_SIZE, offset=offset, since=hq.since, until=hq.until)
        )
    else:
        items, total = _items(
            rt.corrections(
                limit=PAGE_SIZE, offset=offset, since=hq.since, until=hq.until, status=hq.status
            )
        )
    plot_items, plot_total = _items(
        rt.corrections(limit=PLOT_LIMIT, offset=0, since=hq.since, until=hq.until, status=hq.status)
    )
    over_time, deviation = _plot_points(plot_items)
    pages = max(1, math.ceil(total / PAGE_SIZE))
    return render_page(
        request,
        "history.html",
        me,
        "history",
        hq=hq,
        items=items,
        total=total,
        pages=pages,
        plot_time=Markup(plots.correction_over_time(over_time)),
        plot_deviation=Markup(plots.deviation_picture(deviation)),
        plot_count=len(plot_items),
        plot_total=plot_total,
        plot_limit=PLOT_LIMIT,
    )


CORRECTION_COLUMNS: Final = (
    "id",
    "t",
    "time_utc",
    "value_deg",
    "status",
    "reason",
    "ref_az_deg",
    "pointing_az_deg",
    "compass_deg",
    "lat",
    "lon",
    "satellite_name",
    "method",
    "decided_by",
    "decided_at",
    "decision_reason",
    "deployment_id",
)
ACTION_COLUMNS: Final = (
    "id",
    "t",
    "time_utc",
    "author",
    "role",
    "action",
    "target_id",
    "value",
    "reason",
    "remote_addr",
)


def _csv_cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, dict | list):
        return json.dumps(value, separators=(",", ":"))
    text = str(value)
    # spreadsheet formula injection: a cell must not start with = + - @ unless it is a number
    # (a stored number; app/csvfile.py)
    return csvfile.guard(text, number=views.num(value) is not None)


def _csv_rows(rt: Service, hq: HistoryQuery) -> Iterator[str]:
    columns = ACTION_COLUMNS if hq.kind == "actions" else CORRECTION_COLUMNS
    w = CsvWriter()
    w.row(columns)
    offset = 0
    while True:
        if hq.kind == "actions":
            got = rt.actions(limit=CSV_CHUNK, offset=offset, since=hq.since, until=hq.until)
        else:
            got = rt.corrections(
                limit=CSV_CHUNK, offset=offset, since=hq.since, until=hq.until, status=hq.status
            )
        items, _ = _items(got)
        for item in items:
            row = dict(item)
            row["time_utc"] = item.get("t_iso")  # ISO 8601 UTC, ms and Z (docs/api.md)
            w.row([_csv_cell(row.get(c)) for c in columns])
        yield w.take()
        if len(items) < CSV_CHUNK:
            return
        offset += CSV_CHUNK


@router.get("/history/{kind}.csv")
def history_csv(request: Request, me: Viewer, kind: str) -> Response:
    if me is None:
        return to_login(request)
    if kind not in ("corrections", "actions"):
        return Response(status_code=404)
    hq = _history_query(request)
    hq = HistoryQuery(kind, hq.status, hq.since, hq.until, hq.since_text, hq.until_text, 1)
    return csv_stream(_csv_rows(runtime_of(request), hq), kind)
