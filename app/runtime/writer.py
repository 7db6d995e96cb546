"""The store's writer: one thread that runs store calls in order (:class:`_Writer`), or, under
a simulated clock, each call at once on the caller's thread (:class:`InlineWriter`).
Failures are counted and remembered for /status and /readyz; they never reach the heading path.
"""

from __future__ import annotations

import concurrent.futures
import logging
import time
from collections.abc import Callable
from typing import TypeVar

from app.store import StoreError

log = logging.getLogger("satcompass.runtime")

T = TypeVar("T")


class _Writer:
    """Runs store calls on one thread, in order. Failures are counted and remembered."""

    def __init__(self) -> None:
        self._pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="store-writer")
        self.pending = 0
        self.failures = 0
        self.last_error: str | None = None
        self.last_error_t: float | None = None
        self.ok_since: float | None = time.time()

    def submit(self, fn: Callable[[], T]) -> concurrent.futures.Future[T]:
        self.pending += 1
        return self._pool.submit(self._run, fn)

    def _run(self, fn: Callable[[], T]) -> T:
        try:
            result = fn()
        except Exception as e:
            self.failures += 1
            self.last_error = str(e) if isinstance(e, StoreError) else f"{type(e).__name__}: {e}"
            self.last_error_t = time.time()
            self.ok_since = None
            log.error("store: %s", self.last_error)
            raise
        else:
            if self.ok_since is None:
                self.ok_since = time.time()
            return result
        finally:
            self.pending -= 1

    def fire(self, fn: Callable[[], object]) -> None:
        """Submit and do not wait; the failure (if any) is counted by ``submit``."""
        fut = self.submit(fn)
        fut.add_done_callback(lambda f: f.exception())  # retrieve, so nothing is logged twice

    @property
    def healthy(self) -> bool:
        return self.ok_since is not None

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=False)


class InlineWriter(_Writer):
    """The writer of a runtime under a simulated clock (``satcompass replay``): each store call
    runs at once on the caller's thread, in order, and its future is done when ``submit``
    returns. Failures are counted as by the writer thread."""

    def __init__(self) -> None:
        super().__init__()
        self._pool.shutdown(wait=False)

    def submit(self, fn: Callable[[], T]) -> concurrent.futures.Future[T]:
        self.pending += 1
        fut: concurrent.futures.Future[T] = concurrent.futures.Future()
        try:
            fut.set_result(self._run(fn))
        except Exception as e:
            fut.set_exception(e)
        return fut

    def close(self) -> None:
        return None
