"""A small fire-control client for satcompass (docs/integration.md): standard library + httpx.

It reads the heading with its validity (mode) and uncertainty, turns a relative radar bearing
into a true one on the server (`/bearing`), and follows the live stream (SSE) with reconnect
and resume (`Last-Event-ID`). What it prints is one JSON object per line, so a test (or a
person) can check it:

    python examples/fire_control_client.py --base http://127.0.0.1:8080 --token sct_... \
        --relative 30 --listen-s 10

Exit status: 0 when a usable heading (mode A, or E within --max-uncertainty) was seen, 3 when
not (the decision rule of docs/integration.md, in `usable`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Iterator
from typing import Any

import httpx

# What each mode means for fire control (docs/integration.md)
USE = "use"
USE_WITH_UNCERTAINTY = "use only if its uncertainty fits your budget; not for engagement otherwise"
OPERATOR = "operator's value: not satellite-verified"
DO_NOT_USE = "do not use"
MODE_MEANING = {"A": USE, "E": USE_WITH_UNCERTAINTY, "M": OPERATOR, "V": DO_NOT_USE}


def usable(heading: dict[str, Any], max_uncertainty_deg: float) -> bool:
    """Our rule: A is used; E only within the budget; M and V are not used for engagement."""
    mode = heading.get("mode")
    u = heading.get("uncertainty_deg")
    if heading.get("heading_deg") is None or u is None:
        return False
    if mode == "A":
        return True
    return mode == "E" and u <= max_uncertainty_deg


def emit(kind: str, **fields: Any) -> None:
    print(json.dumps({"kind": kind, **fields}), flush=True)


class Client:
    def __init__(self, base: str, token: str, timeout_s: float = 5.0) -> None:
        self.http = httpx.Client(
            base_url=base.rstrip("/") + "/api/v1",
            headers={"Authorization": f"Bearer {token}"},
            timeout=timeout_s,
        )
        self.last_event_id: str | None = None

    def heading(self) -> dict[str, Any]:
        r = self.http.get("/heading")
        r.raise_for_status()
        body: dict[str, Any] = r.json()
        return body

    def bearing(self, relative_deg: float, at: str | None = None) -> dict[str, Any]:
        """True bearing of a relative one, now or at an ISO time of the last 60 s. An error
        answer is raised with the field it names (`relative_deg`, `time`)."""
        body: dict[str, Any] = {"relative_deg": relative_deg}
        if at is not None:
            body["time"] = at
        r = self.http.post("/bearing", json=body)
        if r.status_code == 422:
            err = r.json()
            raise ValueError(f"{err.get('field')}: {err.get('detail')}")
        r.raise_for_status()
        answer: dict[str, Any] = r.json()
        return answer

    def events(self, listen_s: float, retry_s: float = 2.0) -> Iterator[dict[str, Any]]:
        """The stream's events for `listen_s` seconds, reconnecting after a lost link (waiting
        the server's `retry:`) and resuming with `Last-Event-ID`, so no discrete event
        (proposal, correction, alarm, action) is missed across a reconnect."""
        deadline = time.monotonic() + listen_s
        while time.monotonic() < deadline:
            headers = {"Last-Event-ID": self.last_event_id} if self.last_event_id else {}
            try:
                with self.http.stream("GET", "/stream", headers=headers, timeout=20.0) as r:
                    r.raise_for_status()
                    emit("connected", resume_from=self.last_event_id)
                    for ev in _parse(r.iter_lines()):
                        if "retry" in ev:
                            retry_s = ev["retry"] / 1000.0
                        if ev.get("id"):
                            self.last_event_id = ev["id"]
                        yield ev
                        if time.monotonic() >= deadline:
                            return
            except (httpx.TransportError, httpx.HTTPStatusError) as e:
                emit("link_lost", error=str(e), retry_s=retry_s)
                # a heading not refreshed is stale: stop using it until the link is back
                time.sleep(retry_s)


def _parse(lines: Iterator[str]) -> Iterator[dict[str, Any]]:
    block: dict[str, str] = {}
    for line in lines:
        if line == "":
            if "data" in block:
                ev: dict[str, Any] = {"event": block.get("event", "message")}
                ev["data"] = json.loads(block["data"])
                if "id" in block:
                    ev["id"] = block["id"]
                if "retry" in block:
                    ev["retry"] = int(block["retry"])
                yield ev
            block = {}
        elif not line.startswith(":"):
            name, _, value = line.partition(":")
            block[name] = value[1:] if value.startswith(" ") else value


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", required=True, help="http://host:port of satcompass")
    ap.add_argument("--token", required=True, help="an API token with scope read")
    ap.add_argument("--relative", type=float, default=0.0, help="radar bearing, deg from bow")
    ap.add_argument("--listen-s", type=float, default=5.0, help="follow the stream this long")
    ap.add_argument("--max-uncertainty", type=float, default=0.5, help="budget for mode E, deg")
    args = ap.parse_args(argv)

    c = Client(args.base, args.token)
    h = c.heading()
    emit(
        "heading",
        mode=h["mode"],
        meaning=MODE_MEANING.get(h["mode"], DO_NOT_USE),
        heading_deg=h["heading_deg"],
        uncertainty_deg=h["uncertainty_deg"],
        reason=h.get("reason_text") or h.get("reason") or h.get("state"),
        time=h["time"],
        usable=usable(h, args.max_uncertainty),
    )
    b = c.bearing(args.relative)
    emit(
        "bearing",
        relative_deg=b["relative_deg"],
        true_deg=b["true_deg"],
        mode=b["mode"],
        uncertainty_deg=b["uncertainty_deg"],
        usable=usable({**b, "heading_deg": b["true_deg"]}, args.max_uncertainty),
    )
    seen_usable = usable(h, args.max_uncertainty)
    for ev in c.events(args.listen_s):
        if ev["event"] == "heading":
            seen_usable = seen_usable or usable(ev["data"], args.max_uncertainty)
            continue  # up to 10 Hz: not printed
        if ev["event"] == "status":
            continue
        emit("event", event=ev["event"], id=ev.get("id"), data=ev["data"])
    emit("done", last_event_id=c.last_event_id, usable_seen=seen_usable)
    return 0 if seen_usable else 3


if __name__ == "__main__":
    sys.exit(main())
