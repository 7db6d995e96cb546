"""Start a real `satcompass serve` in a subprocess on 127.0.0.1 (a free port, a fresh database)
and stop it again. Shared by the API, durability and stream tests."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import httpx

from tests.conftest import ROOT, free_port

FAST_SCENARIO = ROOT / "tests" / "browser" / "fast.toml"
ADMIN_PASSWORD = "api-admin-password-1"


@dataclass
class Server:
    base: str
    db: Path
    log: Path
    proc: subprocess.Popen[bytes]

    def cli(self, *args: str, stdin: str | None = None) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "app.cli", *args, "--db", str(self.db)],
            input=stdin, capture_output=True, text=True, timeout=60, cwd=ROOT,
        )  # fmt: skip

    def token(self, scope: str, name: str | None = None) -> str:
        r = self.cli("token", "create", "--scope", scope, "--name", name or f"test-{scope}")
        assert r.returncode == 0, r.stderr
        return r.stdout.strip().splitlines()[-1]

    def log_tail(self, n: int = 3000) -> str:
        return self.log.read_text(errors="replace")[-n:]


@contextlib.contextmanager
def serve(
    tmp: Path,
    *,
    scenario: Path | str | None = FAST_SCENARIO,
    env: Mapping[str, str] | None = None,
    args: tuple[str, ...] = (),
    db: Path | None = None,
    start_s: float = 120.0,  # generous: a busy machine starts a server slowly
    command: str = "serve",
) -> Iterator[Server]:
    port = free_port()
    db = db or tmp / "satcompass.db"
    log_path = tmp / f"server-{port}.log"
    log = log_path.open("wb")
    full_env = {
        **os.environ,
        "SATCOMPASS_ADMIN_PASSWORD": ADMIN_PASSWORD,
        "PYTHONUNBUFFERED": "1",
        **(env or {}),
    }
    cmd = [sys.executable, "-m", "app.cli", command, "--host", "127.0.0.1", "--port", str(port),
           "--db", str(db), *args]  # fmt: skip
    if scenario is not None:
        cmd.append(f"--simulate={scenario}")
    proc = subprocess.Popen(cmd, cwd=ROOT, env=full_env, stdout=log, stderr=subprocess.STDOUT)
    server = Server(f"http://127.0.0.1:{port}", db, log_path, proc)
    deadline = time.monotonic() + start_s
    try:
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"server exited ({proc.returncode}):\n{server.log_tail()}")
            try:
                if httpx.get(server.base + "/api/v1/readyz", timeout=1.0).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"server not ready in {start_s} s:\n{server.log_tail()}")
            time.sleep(0.1)
        yield server
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
        log.close()


def wait_until(fn, timeout_s: float, step_s: float = 0.1):  # type: ignore[no-untyped-def]
    """Poll fn() until it returns something truthy; return it (or fail with the last value)."""
    deadline = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < deadline:
        last = fn()
        if last:
            return last
        time.sleep(step_s)
    raise AssertionError(f"not reached in {timeout_s} s (last: {last!r})")
