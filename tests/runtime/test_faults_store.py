"""Faults at the store, injected into a real ``satcompass serve --config FILE`` that is
correcting (devices fed by this test, see ``test_faults_devices.py``):

- the database locked by another process holding ``BEGIN EXCLUSIVE``;
- the database's filesystem full (a small tmpfs, filled up; needs root to mount, skipped
  otherwise).

What must hold: the failure is reported clearly (``/api/v1/status`` store health names it,
``/readyz`` answers 503, an operator action that cannot be recorded answers 503 saying so),
the engine keeps correcting and the heading consumer never stops getting sentences; when the
fault clears, the next write succeeds and the service is ready again. (SIGKILL during writes:
``test_durability.py``.)
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.runtime.test_faults_devices import (
    COMPASS_ERROR,
    FAST_ENGINE,
    MAX_GAP_S,
    TRUE_HEADING,
    Consumer,
    Devices,
    config,
    status_of,
    tcp_sources,
    wait_applied,
)
from tests.serving import serve, wait_until

LOCKER = """
import sqlite3, sys
c = sqlite3.connect(sys.argv[1], isolation_level=None, timeout=10)
c.execute("BEGIN EXCLUSIVE")
print("locked", flush=True)
sys.stdin.read()
c.execute("ROLLBACK")
"""


def _override(base: str, token: str, value: float) -> httpx.Response:
    return httpx.post(
        base + "/api/v1/corrections/override",
        json={"value_deg": value, "reason": "store fault test"},
        headers={"Authorization": f"Bearer {token}"},
        timeout=30,
    )


def _check_fault_then_recovery(
    tmp_path: Path, db: Path | None, inject: object, clear: object, kind_words: tuple[str, ...]
) -> None:
    consumer = Consumer()
    devices = Devices().start()
    try:
        cfg = config(tmp_path, tcp_sources(devices), consumer.port, engine=FAST_ENGINE)
        with serve(tmp_path, scenario=None, db=db, args=("--config", str(cfg))) as s:
            read = s.token("read")
            operate = s.token("operate")

            def get(path: str) -> dict[str, object]:
                r = httpx.get(s.base + path, headers={"Authorization": f"Bearer {read}"})
                r.raise_for_status()
                result: dict[str, object] = r.json()
                return result

            wait_applied(get)
            assert _override(s.base, operate, 1.0).status_code == 200  # tokens used once
            assert httpx.get(s.base + "/api/v1/readyz").status_code == 200
            mark = consumer.mark()
            with inject(s.db):  # type: ignore[operator]
                r = _override(s.base, operate, 3.0)
                assert r.status_code == 503, r.text
                assert "could not be recorded" in r.json()["detail"]
                st = status_of(get)
                store = st["store"]
                assert store["ok"] is False and store["failures"] >= 1
                assert any(w in store["last_error"].lower() for w in kind_words), store
                rz = httpx.get(s.base + "/api/v1/readyz")
                assert rz.status_code == 503 and rz.json()["store"]["ok"] is False
                # the override was carried out (only its record failed): mode M, 97.5 + 3.0
                wait_until(lambda: abs(consumer.headings()[-1] - 100.5) < 0.01, 3)
                assert st["heading"]["mode"] == "M"
                assert consumer.max_gap_s(mark) < MAX_GAP_S
                # and the engine goes on with its procedure meanwhile
                n = status_of(get)["counts"]["results"]
                wait_until(lambda: status_of(get)["counts"]["results"] > n, 10)
            clear()  # type: ignore[operator]
            # the next write goes through; the service is ready again
            r = _override(s.base, operate, -COMPASS_ERROR)
            assert r.status_code == 200, r.text
            assert status_of(get)["store"]["ok"] is True
            assert httpx.get(s.base + "/api/v1/readyz").status_code == 200
            wait_until(lambda: abs(consumer.headings()[-1] - TRUE_HEADING) < 0.01, 3)
            assert consumer.max_gap_s(mark) < MAX_GAP_S
    finally:
        devices.close()
        consumer.close()


def test_database_locked_by_another_process(tmp_path: Path) -> None:
    @contextlib.contextmanager
    def lock(db: Path) -> Iterator[None]:
        p = subprocess.Popen([sys.executable, "-c", LOCKER, str(db)], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)  # fmt: skip
        try:
            assert p.stdout is not None and p.stdout.readline().strip() == "locked"
            yield
        finally:
            assert p.stdin is not None
            p.stdin.close()
            p.wait(10)

    _check_fault_then_recovery(tmp_path, None, lock, lambda: None, ("lock", "busy"))


def test_database_disk_full(tmp_path: Path) -> None:
    mnt = tmp_path / "small-disk"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mnt)],
                       capture_output=True, text=True)  # fmt: skip
    if r.returncode != 0:
        if os.environ.get("CI") and os.geteuid() == 0:
            pytest.fail(f"cannot mount a tmpfs as root: {r.stderr.strip()}")
        pytest.skip(f"needs root to mount a small tmpfs: {r.stderr.strip()}")
    filler = mnt / "filler"

    @contextlib.contextmanager
    def fill(db: Path) -> Iterator[None]:
        fd = os.open(filler, os.O_WRONLY | os.O_CREAT)
        block = b"\0" * 65536
        try:
            while True:
                try:
                    os.write(fd, block)
                except OSError:
                    try:
                        os.write(fd, b"\0" * 512)
                    except OSError:
                        break
        finally:
            os.close(fd)
        yield

    try:
        _check_fault_then_recovery(
            tmp_path, mnt / "satcompass.db", fill, lambda: filler.unlink(), ("full", "disk")
        )
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)
