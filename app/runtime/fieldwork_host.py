"""The runtime as the field-work service sees it (:class:`app.fieldwork.FieldWorkHost`).

The field-work service (app/fieldwork/) is built by the wiring against this small adapter, not
against the runtime itself: it reads the store and the latest heading, listens to headings,
hands writes to the writer thread and gives its tasks to the runtime to cancel on stop.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

from app.engine import HeadingOutput
from app.store import Store

if TYPE_CHECKING:
    from app.runtime.views import Views

T = TypeVar("T")


class FieldWorkHost:
    """:class:`app.fieldwork.FieldWorkHost` over the runtime (typed as its :class:`Views` layer, which holds every name used here)."""

    def __init__(self, rt: Views) -> None:
        self._rt = rt

    @property
    def store(self) -> Store:
        return self._rt.store

    @property
    def heading_listeners(self) -> list[Callable[[HeadingOutput], None]] | None:
        return self._rt.heading_listeners

    def now(self) -> float:
        return self._rt._clock()

    def latest_heading(self) -> HeadingOutput | None:
        return self._rt._heading

    def heading(self) -> dict[str, Any]:
        return dict(self._rt.heading())

    def compass_timeout_s(self) -> float:
        return float(self._rt.engine.config.compass_timeout_s)

    def submit(self, fn: Callable[[], T]) -> concurrent.futures.Future[T]:
        return self._rt._writer.submit(fn)

    def own(self, task: asyncio.Task[None]) -> None:
        self._rt._tasks.append(task)  # the runtime cancels and awaits its tasks on stop
