"""A CSV export as an HTTP download, the same for both faces: ``text/csv; charset=utf-8``,
an attachment named ``satcompass-<name>-<UTC stamp>.csv``, never cached. The table itself is
written by :mod:`app.csvfile`."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import UTC, datetime

from fastapi.responses import Response, StreamingResponse

CSV_MEDIA_TYPE = "text/csv; charset=utf-8"


def _headers(name: str) -> dict[str, str]:
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    return {
        "Content-Disposition": f'attachment; filename="satcompass-{name}-{stamp}.csv"',
        "Cache-Control": "no-store",
    }


def csv_download(text: str, name: str) -> Response:
    """A whole CSV text as a download."""
    return Response(text, media_type=CSV_MEDIA_TYPE, headers=_headers(name))


def csv_stream(chunks: Iterator[str], name: str) -> StreamingResponse:
    """A CSV export written while it is sent (a long history), as a download."""
    return StreamingResponse(chunks, media_type=CSV_MEDIA_TYPE, headers=_headers(name))
