"""Shared by the benchmark modules (not a benchmark itself: its name starts with ``_``).

- :func:`machine`: what the figures were measured on (nproc, CPU model, Python, load).
- :func:`write_result`: one JSON file per benchmark under ``var/bench/`` (git-ignored).
- :class:`Satcompass`: a real ``satcompass serve --config FILE`` subprocess on 127.0.0.1 with a
  fresh database, its readiness, bearer tokens and its /api/v1/status.
- :func:`cpu_seconds`, :func:`rss_bytes`: a process's CPU time (``/proc/PID/stat``) and resident
  set (``/proc/PID/status``).
- :func:`summary_ms`: p50 / p99 / max of a list of nanosecond durations.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parent.parent
VAR = ROOT / "var" / "bench"
ADMIN_PASSWORD = "bench-admin-password-1"
CLK_TCK = os.sysconf("SC_CLK_TCK")


def machine() -> dict[str, Any]:
    model = "?"
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return {
        "nproc": os.cpu_count(),
        "cpu": model,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "loadavg_at_start": [round(x, 2) for x in os.getloadavg()],
    }


def write_result(name: str, data: Mapping[str, Any], command: str) -> Path:
    VAR.mkdir(parents=True, exist_ok=True)
    path = VAR / f"{name}.json"
    out = {
        "bench": name,
        "command": command,
        "commit": _git_describe(),
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "machine": machine(),
        **data,
    }
    path.write_text(json.dumps(out, indent=2, sort_keys=False) + "\n")
    print(f"wrote {path.relative_to(ROOT)}")
    return path


def _git_describe() -> str:
    try:
        r = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=ROOT,
                           capture_output=True, text=True, timeout=10)  # fmt: skip
    except OSError:
        return "?"
    return r.stdout.strip() or "?"


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def summary_ms(durations_ns: Sequence[int]) -> dict[str, float | int | None]:
    """Count, p50, p99, max and mean in milliseconds (nearest-rank percentiles)."""
    v = sorted(durations_ns)
    n = len(v)
    if n == 0:
        return {"n": 0, "p50_ms": None, "p90_ms": None, "p99_ms": None, "p999_ms": None,
                "max_ms": None, "mean_ms": None}  # fmt: skip

    def q(p: float) -> float:
        return v[min(n - 1, max(0, round(p * n + 0.5) - 1))] / 1e6

    return {
        "n": n,
        "p50_ms": round(q(0.50), 4),
        "p90_ms": round(q(0.90), 4),
        "p99_ms": round(q(0.99), 4),
        "p999_ms": round(q(0.999), 4),
        "max_ms": round(v[-1] / 1e6, 4),
        "mean_ms": round(sum(v) / n / 1e6, 4),
    }


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (its own threads; not its children)."""
    stat = Path(f"/proc/{pid}/stat").read_text()
    fields = stat[stat.rindex(")") + 2 :].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime, stime (fields 14, 15)


def rss_bytes(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    return 0


# --------------------------------------------------------------------------------------------
# TOML (the few shapes a bench configuration needs; no writer library in the environment)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML for {v!r}")


def toml(
    *,
    sources: Sequence[Mapping[str, Any]] = (),
    outputs: Sequence[Mapping[str, Any]] = (),
    engine: Mapping[str, Any] | None = None,
    top: Mapping[str, Any] | None = None,
) -> str:
    lines = [f"{k} = {_toml_value(v)}" for k, v in (top or {}).items()]
    if engine:
        lines.append("[engine]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in engine.items()]
    for table, items in (("sources", sources), ("outputs", outputs)):
        for item in items:
            lines.append(f"[[{table}]]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in item.items()]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------
# a real server


@dataclass
class Satcompass:
    """A running ``satcompass serve`` (see :func:`satcompass`)."""

    base: str
    db: Path
    log: Path
    proc: subprocess.Popen[bytes]

    @property
    def pid(self) -> int:
        return self.proc.pid

    def token(self, scope: str = "read") -> str:
        r = subprocess.run(
            [sys.executable, "-m", "app.cli", "token", "create", "--scope", scope, "--name",
             f"bench-{scope}", "--db", str(self.db)],
            capture_output=True, text=True, timeout=60, cwd=ROOT,
        )  # fmt: skip
        if r.returncode != 0:
            raise RuntimeError(f"token create failed: {r.stderr}")
        return r.stdout.strip().splitlines()[-1]

    def get(self, path: str, token: str, timeout: float = 10.0) -> Any:
        r = httpx.get(
            self.base + path, headers={"Authorization": f"Bearer {token}"}, timeout=timeout
        )
        r.raise_for_status()
        return r.json()

    def log_tail(self, n: int = 3000) -> str:
        return self.log.read_text(errors="replace")[-n:]


@contextlib.contextmanager
def satcompass(
    workdir: Path,
    config_text: str,
    *,
    env: Mapping[str, str] | None = None,
    start_s: float = 30.0,
) -> Iterator[Satcompass]:
    """Start ``satcompass serve --config FILE`` on a free port of 127.0.0.1 with a fresh
    database in ``workdir``; stop it (SIGINT, then SIGKILL) on exit."""
    workdir.mkdir(parents=True, exist_ok=True)
    port = free_port()
    cfg = workdir / "satcompass.toml"
    cfg.write_text(config_text)
    db = workdir / "satcompass.db"
    for suffix in ("", "-wal", "-shm"):
        with contextlib.suppress(FileNotFoundError):
            Path(str(db) + suffix).unlink()
    log_path = workdir / f"server-{port}.log"
    log = log_path.open("wb")
    full_env = {
        **os.environ,
        "SATCOMPASS_ADMIN_PASSWORD": ADMIN_PASSWORD,
        "PYTHONUNBUFFERED": "1",
        **(env or {}),
    }
    cmd = [sys.executable, "-m", "app.cli", "serve", "--config", str(cfg), "--host",
           "127.0.0.1", "--port", str(port), "--db", str(db)]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=ROOT, env=full_env, stdout=log, stderr=subprocess.STDOUT)
    server = Satcompass(f"http://127.0.0.1:{port}", db, log_path, proc)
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
        stop(proc)
        log.close()


def stop(proc: subprocess.Popen[Any], timeout_s: float = 10.0) -> None:
    """SIGINT, wait, then SIGKILL: a process this bench started, by its own handle."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


def helper(module: str, *args: str, **kw: Any) -> subprocess.Popen[str]:
    """Start ``python -m bench.<module> ARGS`` (a load generator, SSE clients, a feeder) as a
    separate process with pipes for its stdin and stdout."""
    return subprocess.Popen(
        [sys.executable, "-m", f"bench.{module}", *args],
        cwd=ROOT,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        **kw,
    )


def wait_until(fn: Any, timeout_s: float, step_s: float = 0.05) -> Any:
    deadline = time.monotonic() + timeout_s
    last = None
    while time.monotonic() < deadline:
        last = fn()
        if last:
            return last
        time.sleep(step_s)
    raise TimeoutError(f"not reached in {timeout_s} s (last: {last!r})")


def scheduling_noise(seconds: float = 3.0, sleep_s: float = 0.002) -> dict[str, float]:
    """How late this machine wakes a sleeping thread (ms over the requested sleep): the floor
    under every tail latency measured here, taken in the same run."""
    late: list[int] = []
    pc = time.perf_counter_ns
    end = pc() + int(seconds * 1e9)
    want = int(sleep_s * 1e9)
    while pc() < end:
        t = pc()
        time.sleep(sleep_s)
        late.append(pc() - t - want)
    s = summary_ms(late)
    p999 = sorted(late)[min(len(late) - 1, int(len(late) * 0.999))] / 1e6
    return {"p50_ms": s["p50_ms"], "p99_ms": s["p99_ms"], "p999_ms": round(p999, 3),
            "max_ms": s["max_ms"], "n": s["n"], "sleep_ms": sleep_s * 1e3}  # fmt: skip
