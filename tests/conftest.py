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

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
"""The repository root (the folder with pyproject.toml)."""
