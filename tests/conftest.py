"""What every test folder shares: the repository root and the small helpers the tests wait with.

Theory of operation
-------------------
The tests mirror the package: ``tests/engine`` tests ``app/engine``, ``tests/devices`` tests
``app/devices``, and a top-level module's tests sit at the top (``tests/test_geodesy.py``). Every
folder is a package of ``tests``, so there is one way to import a shared helper, from the
repository root: ``from tests.conftest import until`` and ``from tests.serving import serve``.
pytest loads this file as ``tests.conftest`` too, so a test that imports it gets the very module
pytest loaded, not a second copy. ``tests/browser`` is the exception: no ``__init__.py``, its own
conftest and process (see the Makefile), and its helpers imported as ``console_support``.

This file defines no fixtures and no hooks: it only holds the shared helpers, so it changes
nothing about how any test runs.
"""

from __future__ import annotations

import asyncio
import socket
import time
from collections.abc import Awaitable, Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
"""The repository root (the folder with pyproject.toml)."""


async def until(cond: Callable[[], bool], within: float = 3.0, step: float = 0.01) -> float:
    """Wait (in the running loop) until ``cond()`` holds; return how long it took. Fails the test
    with an AssertionError after ``within`` seconds: a condition, never a fixed sleep."""
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > within:
            raise AssertionError(f"condition not met within {within} s")
        await asyncio.sleep(step)
    return time.monotonic() - t0


def run(coro: Callable[[], Awaitable[object]], timeout: float = 8.0) -> None:
    """Run an async test body in a fresh event loop, failing it after ``timeout`` seconds."""
    asyncio.run(asyncio.wait_for(coro(), timeout=timeout))


def free_port() -> int:
    """A TCP port of 127.0.0.1 that was free a moment ago (the OS chose it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Clock:
    """A settable clock to hand a component as its ``clock``: times are data here, not waits.
    Starts at 2027-01-15 (1.8e9 s); a test moves it with ``clock.t += 60``."""

    def __init__(self, t: float = 1_800_000_000.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t
