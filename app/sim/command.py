"""What ``satcompass simulate`` does: write a recorded log, or serve the devices in real time."""

from __future__ import annotations

import asyncio
import json
import sys
from collections.abc import Mapping
from typing import IO, Any

from app.nmea.logfile import format_log_line
from app.sim.serve import SimulatorServer
from app.sim.simulator import ROLES, Simulator, TruthSample


def parse_ports(text: str) -> int | dict[str, int]:
    """``0`` (ephemeral), a base port (roles on base, base+1, base+2), or
    ``compass=10110,gps=10111,acu=10112`` (any subset). ValueError when malformed."""
    text = text.strip()
    if "=" not in text:
        port = int(text)
        if not 0 <= port <= 65533:
            raise ValueError(f"--tcp {text!r}: port out of range")
        return port
    out: dict[str, int] = {}
    for part in text.split(","):
        role, _, value = part.partition("=")
        role = role.strip()
        if role not in ROLES:
            raise ValueError(f"--tcp {text!r}: role {role!r} is not one of {', '.join(ROLES)}")
        port = int(value)
        if not 0 <= port <= 65535:
            raise ValueError(f"--tcp {text!r}: port {port} out of range")
        out[role] = port
    return out


def _write_truth(out: IO[str], samples: list[TruthSample]) -> None:
    for s in samples:
        out.write(json.dumps(s.as_dict(), separators=(",", ":")) + "\n")


def write_log(sim: Simulator, duration_s: float, log: IO[str], truth: IO[str] | None) -> int:
    """Run ``sim`` for ``duration_s`` without waiting; write the recorded log (and the truth as
    JSON lines). Returns the number of sentences written."""
    sc = sim.scenario
    log.write(
        f"# satcompass simulate: scenario {sc.name}, seed {sim.seed}, {duration_s:g} s from "
        f"{sc.start.isoformat()} (t = seconds from then), satellite {sc.satellite.name} "
        f"{sc.satellite.lon_deg:g}E\n"
    )
    n = 0
    for t, channel, line in sim.iter_lines(duration_s):
        log.write(format_log_line(t, channel, line) + "\n")  # type: ignore[arg-type]
        n += 1
        if truth is not None and n % 2000 == 0:
            _write_truth(truth, sim.take_truth())
    if truth is not None:
        _write_truth(truth, sim.take_truth())
    return n


async def serve(
    sim: Simulator,
    *,
    pty: bool,
    tcp: int | Mapping[str, int] | None,
    host: str,
    speed: float,
    duration_s: float | None,
    truth: IO[str] | None,
    out: IO[str] = sys.stdout,
) -> None:
    """Serve the devices in real time (until cancelled, or for ``duration_s`` simulated
    seconds); print ``role path`` / ``role host:port`` per endpoint first."""
    on_truth: Any = None
    if truth is not None:
        t_out = truth

        def on_truth(samples: list[TruthSample]) -> None:
            _write_truth(t_out, samples)
            t_out.flush()

    server = SimulatorServer(sim, speed=speed, on_truth=on_truth)
    try:
        if pty:
            for role, path in server.open_ptys().items():
                out.write(f"{role} {path}\n")
        if tcp is not None:
            for role, (h, p) in (await server.serve_tcp(host, tcp)).items():
                out.write(f"{role} {h}:{p}\n")
        out.flush()
        await server.start()
        if duration_s is None:
            await asyncio.Event().wait()
        else:
            await asyncio.sleep(duration_s / speed)
    finally:
        await server.stop()
