"""The runtime's parts: the dispatch table covers every event the engine emits."""

from __future__ import annotations

from typing import get_args

from app.engine import Event, HeadingOutput
from app.runtime.dispatch import ON_EVENT


def test_every_event_the_engine_emits_but_the_heading_has_its_line_in_the_dispatch_table() -> None:
    # the heading (one per compass sample) is handled before the table, on the hot path
    assert set(ON_EVENT) == set(get_args(Event)) - {HeadingOutput}
