"""A real SNMP agent for the tests: Debian's net-snmp ``snmpd``, serving an ACU's values.

``snmpd`` runs in the foreground on a free UDP port of 127.0.0.1 with a configuration of its own
(``-C -c``: no system files read), and hands the subtree of our reference model (Net-SNMP's
playpen, see app/devices/snmp_models/playpen.toml) to this file run as its ``pass_persist``
script. The script answers from a JSON file the test rewrites (``AcuAgent.set``) and appends
every SET it receives to a log (``AcuAgent.sets``), so a test can change the antenna's state
under a running source and see the heading the source wrote.

Run as a script (by snmpd only): ``python snmp_agent.py VALUES.json SETS.log``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

SUBTREE = ".1.3.6.1.4.1.8072.9999.9999.1"
FIELD_OIDS = {  # the playpen model's fields -> (OID, SNMP type)
    "mode": (f"{SUBTREE}.1.0", "integer"),
    "lock": (f"{SUBTREE}.2.0", "integer"),
    "sat_id": (f"{SUBTREE}.3.0", "string"),
    "sat_lon": (f"{SUBTREE}.4.0", "integer"),
    "az_rel": (f"{SUBTREE}.5.0", "integer"),
    "az_true": (f"{SUBTREE}.6.0", "integer"),
    "hdg_used": (f"{SUBTREE}.7.0", "integer"),
    "el": (f"{SUBTREE}.8.0", "integer"),
    "signal": (f"{SUBTREE}.9.0", "integer"),
    "heading": (f"{SUBTREE}.10.0", "integer"),
}
SNMPD = shutil.which("snmpd") or "/usr/sbin/snmpd"


def tracking(**over: Any) -> dict[str, Any]:
    """Raw values of an ACU tracking Koreasat 5 with lock (tenths of a degree as the model has)."""
    v: dict[str, Any] = {
        "mode": 3,
        "lock": 1,
        "sat_id": "KS5",
        "sat_lon": 1130,
        "az_rel": 1234,
        "az_true": 2134,
        "hdg_used": 900,
        "el": 430,
        "signal": 2000,
        "heading": 900,
    }
    v.update(over)
    return v


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class AcuAgent:
    """snmpd + this script, in a temporary directory; ``start``/``stop`` may be called again."""

    def __init__(self, values: dict[str, Any] | None = None) -> None:
        self.dir = Path(tempfile.mkdtemp(prefix="satcompass-snmpd-"))
        self.values_path = self.dir / "values.json"
        self.sets_path = self.dir / "sets.log"
        self.port = free_udp_port()
        self.proc: subprocess.Popen[bytes] | None = None
        self.set(**(values if values is not None else tracking()))
        conf = self.dir / "snmpd.conf"
        conf.write_text(
            "rocommunity public 127.0.0.1\n"
            "rwcommunity private 127.0.0.1\n"
            "master no\n"
            f"pass_persist {SUBTREE} {sys.executable} {Path(__file__).resolve()} "
            f"{self.values_path} {self.sets_path}\n",
            encoding="utf-8",
        )
        self.conf = conf

    def set(self, **values: Any) -> None:
        """Replace the served values (fields missing from ``values`` are not served)."""
        tmp = self.values_path.with_suffix(".tmp")
        tmp.write_text(json.dumps(values), encoding="utf-8")
        os.replace(tmp, self.values_path)

    def sets(self) -> list[tuple[str, str]]:
        """(OID, value) of every SET received so far."""
        if not self.sets_path.exists():
            return []
        out = []
        for line in self.sets_path.read_text(encoding="utf-8").splitlines():
            oid, _, value = line.partition(" ")
            out.append((oid, value))
        return out

    def start(self) -> None:
        env = dict(os.environ, MIBS="", SNMP_PERSISTENT_DIR=str(self.dir / "persist"))
        self.proc = subprocess.Popen(
            [
                SNMPD,
                *("-f", "-Lf", str(self.dir / "snmpd.log"), "-C", "-c", str(self.conf)),
                *("-p", str(self.dir / "snmpd.pid"), f"udp:127.0.0.1:{self.port}"),
            ],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        self.wait_ready()

    def wait_ready(self, within: float = 30.0) -> None:
        """Until the agent answers a GET of the mode OID through the pass_persist script."""
        deadline = time.monotonic() + within
        while time.monotonic() < deadline:
            assert self.proc is not None
            if self.proc.poll() is not None:
                log = (self.dir / "snmpd.log").read_text(errors="replace")
                raise AssertionError(f"snmpd exited with {self.proc.returncode}: {log[-2000:]}")
            if _answers(self.port):
                return
            time.sleep(0.1)
        raise AssertionError(f"snmpd on port {self.port} did not answer within {within} s")

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=15)
        self.proc = None

    def close(self) -> None:
        self.stop()
        shutil.rmtree(self.dir, ignore_errors=True)


def _answers(port: int) -> bool:
    """One SNMPv2c GET of the mode OID: True once the pass_persist script serves it."""

    async def get() -> bool:
        from pyasn1.type import univ
        from pysnmp.hlapi.v1arch.asyncio import (
            CommunityData,
            SnmpDispatcher,
            UdpTransportTarget,
            get_cmd,
        )

        d = SnmpDispatcher()
        try:
            target = await UdpTransportTarget.create(("127.0.0.1", port), timeout=0.5, retries=0)
            oid = FIELD_OIDS["mode"][0]
            err, status, _, binds = await get_cmd(
                d, CommunityData("public", mpModel=1), target, (oid, univ.Null(""))
            )
            return not err and not int(status) and isinstance(binds[0][1], univ.Integer)
        finally:
            d.transport_dispatcher.close_dispatcher()

    return asyncio.run(get())


# ------------------------------------------------------------------------------------------------
# the pass_persist script (snmpd's side)


def _serve(values_path: str, sets_path: str) -> None:  # pragma: no cover - runs under snmpd
    by_oid = {oid: (name, kind) for name, (oid, kind) in FIELD_OIDS.items()}

    def answer(oid: str) -> None:
        with contextlib.suppress(OSError, ValueError):
            values = json.loads(Path(values_path).read_text(encoding="utf-8"))
            hit = by_oid.get(oid)
            if hit is not None and hit[0] in values:
                print(oid, hit[1], str(values[hit[0]]), sep="\n", flush=True)
                return
        print("NONE", flush=True)

    for line in sys.stdin:
        cmd = line.strip()
        if cmd == "PING":
            print("PONG", flush=True)
        elif cmd == "get":
            answer(sys.stdin.readline().strip())
        elif cmd == "getnext":
            sys.stdin.readline()
            print("NONE", flush=True)
        elif cmd == "set":
            oid = sys.stdin.readline().strip()
            typed = sys.stdin.readline().strip()
            if by_oid.get(oid, ("",))[0] != "heading":
                print("not-writable", flush=True)
                continue
            value = typed.partition(" ")[2]
            with open(sets_path, "a", encoding="utf-8") as f:
                f.write(f"{oid} {value}\n")
            values = json.loads(Path(values_path).read_text(encoding="utf-8"))
            values["heading"] = int(value)
            Path(values_path).write_text(json.dumps(values), encoding="utf-8")
            print("DONE", flush=True)
        elif not cmd:
            return


if __name__ == "__main__":  # pragma: no cover
    _serve(sys.argv[1], sys.argv[2])
