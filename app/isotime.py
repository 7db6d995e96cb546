"""The one format for a time shown to a person or another program: ISO 8601 UTC with
milliseconds and ``Z`` (docs/api.md, "Times and numbers"). Used by the runtime, the API's wire
rule, the MQTT publisher and the fleet view alike."""

from __future__ import annotations

from datetime import UTC, datetime


def iso(t: float | None) -> str | None:
    """UNIX seconds -> ``2026-12-16T18:02:11.123Z``; None stays None."""
    if t is None:
        return None
    return datetime.fromtimestamp(t, UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")
