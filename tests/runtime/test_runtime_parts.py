"""The runtime's parts: the dispatch table covers every event the engine emits, and the faces
reach the runtime through its service, never through the store."""

from __future__ import annotations

import ast
from pathlib import Path
from typing import get_args

from app.engine import Event, HeadingOutput
from app.runtime.dispatch import ON_EVENT

ROOT = Path(__file__).resolve().parents[2]


def test_every_event_the_engine_emits_but_the_heading_has_its_line_in_the_dispatch_table() -> None:
    # the heading (one per compass sample) is handled before the table, on the hot path
    assert set(ON_EVENT) == set(get_args(Event)) - {HeadingOutput}


def _faces() -> list[Path]:
    return sorted(
        p for face in ("api", "web", "faces") for p in (ROOT / "app" / face).rglob("*.py")
    )


def test_the_faces_ask_the_service_and_never_reach_the_store() -> None:
    offenders = []
    for path in _faces():
        for node in ast.walk(ast.parse(path.read_text())):
            imported = (
                [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else []
            )
            if any(m == "app.store" or m.startswith("app.store.") for m in imported) or (
                isinstance(node, ast.Attribute) and node.attr == "store"
            ):
                offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert offenders == []
