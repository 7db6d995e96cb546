"""The streams against a real server: SSE events carry ids and a retry, a client that comes back
with Last-Event-ID is sent the discrete events it missed (and only those), and a WebSocket
without credentials is closed with the documented code 1008."""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.serving import Server, serve

SseEvent = dict[str, Any]


def sse_events(lines: Iterator[str]) -> Iterator[SseEvent]:
    """Parse an SSE line stream into events: {"event", "data" (JSON), "id"?, "retry"?}."""
    block: dict[str, str] = {}
    for line in lines:
        if line == "":
            if "data" in block:
                out: SseEvent = {"event": block.get("event", "message"), "id": block.get("id")}
                out["data"] = json.loads(block["data"])
                if "retry" in block:
                    out["retry"] = int(block["retry"])
                yield out
            block = {}
        elif not line.startswith(":"):
            name, _, value = line.partition(":")
            block[name] = value[1:] if value.startswith(" ") else value


def read_until(
    server: Server,
    token: str,
    done: Callable[[list[SseEvent]], bool],
    last_event_id: str | None = None,
    limit_s: float = 60.0,
) -> list[SseEvent]:
    headers = {"Authorization": f"Bearer {token}"}
    if last_event_id is not None:
        headers["Last-Event-ID"] = last_event_id
    seen: list[SseEvent] = []
    deadline = time.monotonic() + limit_s
    with httpx.stream("GET", server.base + "/api/v1/stream", headers=headers, timeout=20.0) as r:
        assert r.status_code == 200
        for ev in sse_events(r.iter_lines()):
            seen.append(ev)
            if done(seen) or time.monotonic() > deadline:
                break
    assert done(seen), [(e["event"], e["id"]) for e in seen][-20:]
    return seen


def override(server: Server, token: str, value: float, reason: str) -> None:
    r = httpx.post(
        server.base + "/api/v1/corrections/override",
        headers={"Authorization": f"Bearer {token}"},
        json={"value_deg": value, "reason": reason},
        timeout=20,
    )
    assert r.status_code == 200, r.text


def actions_with(events: list[SseEvent], reason: str) -> list[SseEvent]:
    return [e for e in events if e["event"] == "action" and e["data"].get("reason") == reason]


def test_sse_resume_with_last_event_id_replays_the_missed_events(tmp_path: Path) -> None:
    with serve(tmp_path) as s:
        read, operate = s.token("read"), s.token("operate")
        first = read_until(s, read, lambda seen: any(e["event"] == "status" for e in seen))
        assert first[0]["retry"] == 2000
        assert all(e["id"] is None for e in first if e["event"] in ("heading", "status"))

        acted = False

        def act_then_see_it(evs: list[SseEvent]) -> bool:
            nonlocal acted
            if not acted and any(e["event"] == "status" for e in evs):
                override(s, operate, 1.0, "before the gap")  # while this client listens
                acted = True
            return bool(actions_with(evs, "before the gap"))

        seen = read_until(s, read, act_then_see_it)
        last = actions_with(seen, "before the gap")[-1]
        assert last["id"], last
        # the client is gone: three actions happen meanwhile
        for i, value in enumerate((1.5, 2.0, 2.5)):
            override(s, operate, value, f"in the gap {i}")

        def all_three(evs: list[SseEvent]) -> bool:
            return all(actions_with(evs, f"in the gap {i}") for i in range(3))

        resumed = read_until(s, read, all_three, last_event_id=last["id"])
        discrete = [e for e in resumed if e["id"] is not None]
        reasons = [e["data"].get("reason") for e in discrete if e["event"] == "action"]
        assert reasons[:3] == ["in the gap 0", "in the gap 1", "in the gap 2"]
        assert actions_with(resumed, "before the gap") == []  # not sent twice
        ids = [e["id"] for e in discrete]
        assert len(set(ids)) == len(ids)
        # the missed events come before the live picture
        assert resumed[0]["id"] is not None and resumed[0]["event"] != "status"

        # an id from another life of the server (a restart): every kept event of this one
        everything = read_until(s, read, all_three, last_event_id="0.5")
        assert actions_with(everything, "before the gap")


def test_a_websocket_without_credentials_is_closed_with_1008(tmp_path: Path) -> None:
    import websockets
    from websockets.exceptions import ConnectionClosed

    async def scenario(url: str, good: str) -> None:
        for bad in (url, url + "?token=sct_not-a-token"):
            async with websockets.connect(bad) as ws:  # the handshake is accepted
                with pytest.raises(ConnectionClosed) as closed:
                    await asyncio.wait_for(ws.recv(), 10.0)
            assert closed.value.rcvd is not None and closed.value.rcvd.code == 1008
        async with websockets.connect(url + f"?token={good}") as ws:
            msg = json.loads(await asyncio.wait_for(ws.recv(), 10.0))
            assert msg["event"] in ("status", "heading")

    with serve(tmp_path) as s:
        asyncio.run(scenario(s.base.replace("http", "ws") + "/api/v1/ws", s.token("read")))


pytestmark = pytest.mark.timeout(240)
