"""Faults at the devices, injected into a real ``satcompass serve --config FILE`` (subprocess,
127.0.0.1) fed by devices this test controls, with a UDP consumer of the corrected heading:

- the serial compass unplugged and plugged back (its device path is a symlink to a pty: the
  link is removed and the pty closed, then a new pty is linked at the same path);
- a TCP device server killed and restarted on the same port;
- a TCP consumer of the output killed (reset) and a new one connecting;
- the GPS fix lost in the middle of a pointing window;
- the ACU's lock lost in the middle of a pointing window.

What must hold each time: the source goes down and comes back by itself (no restart), the
heading consumer never stops getting sentences (THS goes to V while there is no compass, never
silence: no gap of ``MAX_GAP_S``), no window that saw the fault makes a result, the applied
correction stays in use, and calibration resumes when the fault clears. ``Devices`` and ``Consumer`` are shared with
``test_faults_store.py``.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import socket
import threading
import time
import tty
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

from app.nmea.build import gga, hdt, psats, rmc
from app.nmea.sentences import GGA, PSATS, RMC
from tests.conftest import free_port
from tests.loggen import look
from tests.serving import Server, serve, wait_until

LAT, LON, ALT = 37.7720, 128.9470, 15.0
TRUE_HEADING = 100.0
COMPASS_ERROR = -2.5  # the compass reads 97.5: the correction to find is +2.5
LOOK_AZ, LOOK_EL = look(LAT, LON, ALT, 113.0)

# the consumer is never left without a sentence for this long (outputs send at 10 Hz; the margin
# is for this kind of VM, which stalls for up to ~0.3 s now and then)
MAX_GAP_S = 1.0

# small windows at 10 Hz so a correction takes seconds, not minutes
FAST_ENGINE = {"settle_s": 1.0, "acu_gap_s": 2.0, "fix_max_age_s": 2.0}


# --------------------------------------------------------------------------------------------
# the devices we control


@dataclass
class DeviceState:
    compass_deg: float = TRUE_HEADING + COMPASS_ERROR
    gps_fix: bool = True
    acu_locked: bool = True
    silent: set[str] = field(default_factory=set)  # roles that send nothing


class Devices:
    """Compass (HDT), GPS (GGA + RMC) and ACU ($PSATS) at 10 Hz, each served on its own TCP
    port of 127.0.0.1 (the server connects to them as to serial-to-Ethernet converters), or the
    compass written to a pty instead (``compass_fd``). One thread sends; ``state`` steers it."""

    def __init__(self, roles: tuple[str, ...] = ("compass", "gps", "acu")) -> None:
        self.state = DeviceState()
        self.listeners: dict[str, socket.socket] = {}
        self.ports: dict[str, int] = {}
        self.conns: dict[str, list[socket.socket]] = {r: [] for r in roles}
        self.compass_fd: int | None = None
        self.sent: dict[str, int] = dict.fromkeys(roles, 0)
        self._stop = threading.Event()
        self._lock = threading.Lock()
        for role in roles:
            self.listen(role)
        self._thread = threading.Thread(target=self._run, daemon=True)

    def listen(self, role: str, port: int = 0) -> None:
        s = socket.socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port))
        s.listen(4)
        s.setblocking(False)
        with self._lock:
            self.listeners[role] = s
            self.ports[role] = s.getsockname()[1]

    def kill(self, role: str) -> None:
        """The device server dies: its listener and its connections are gone (reset)."""
        with self._lock:
            for c in self.conns[role]:
                with contextlib.suppress(OSError):
                    c.setsockopt(
                        socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00"
                    )
                    c.close()
            self.conns[role] = []
            s = self.listeners.pop(role)
            s.close()

    def start(self) -> Devices:
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        with self._lock:
            for s in self.listeners.values():
                s.close()
            for cs in self.conns.values():
                for c in cs:
                    c.close()

    def lines(self, role: str, t: float) -> list[str]:
        st = self.state
        tod = t % 86400.0
        if role == "compass":
            return [hdt(st.compass_deg % 360.0, "HC")]
        if role == "gps":
            q = 1 if st.gps_fix else 0
            return [
                gga(GGA("GP", tod, LAT, LON, q, 9 if q else 0, 0.9, ALT, 20.0)),
                rmc(RMC("GP", tod, st.gps_fix, LAT, LON, 0.0, None, (2026, 12, 1), None, "A")),
            ]
        return [
            psats(PSATS(tod, "T", st.acu_locked, "KS5", 113.0, round(LOOK_AZ - TRUE_HEADING, 2)
                        % 360.0, None, None, round(LOOK_EL, 2), 11.0))
        ]  # fmt: skip

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            with self._lock:
                for role, s in self.listeners.items():
                    with contextlib.suppress(BlockingIOError, OSError):
                        c, _ = s.accept()
                        c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                        self.conns[role].append(c)
                now = time.time()
                for role in self.conns:
                    if role in self.state.silent:
                        continue
                    data = "".join(line + "\r\n" for line in self.lines(role, now)).encode()
                    if role == "compass" and self.compass_fd is not None:
                        with contextlib.suppress(OSError):
                            os.write(self.compass_fd, data)
                            self.sent[role] += 1
                    for c in list(self.conns[role]):
                        try:
                            c.sendall(data)
                            self.sent[role] += 1
                        except OSError:
                            self.conns[role].remove(c)
                            c.close()
            next_t += 0.1
            self._stop.wait(max(0.0, next_t - time.monotonic()))


class Consumer:
    """A UDP consumer of the corrected heading: every datagram with its arrival time."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.got: list[tuple[float, str]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            t = time.monotonic()
            for line in data.decode("ascii", "replace").split("\r\n"):
                if line:
                    self.got.append((t, line))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.sock.close()

    def mark(self) -> int:
        return len(self.got)

    def since(self, mark: int) -> list[tuple[float, str]]:
        return self.got[mark:]

    def max_gap_s(self, mark: int = 0) -> float:
        ts = [t for t, _ in self.got[mark:]]
        return max((b - a for a, b in itertools.pairwise(ts)), default=math.inf)

    def headings(self, mark: int = 0) -> list[float]:
        return [float(s.split(",")[1]) for _, s in self.got[mark:] if s[3:6] == "HDT"]

    def ths_modes(self, mark: int = 0) -> list[str]:
        return [s.split(",")[2].split("*")[0] for _, s in self.got[mark:] if s[3:6] == "THS"]


# --------------------------------------------------------------------------------------------
# the server


def config(
    tmp: Path,
    sources: list[dict[str, Any]],
    consumer_port: int,
    *,
    extra_outputs: list[dict[str, Any]] | None = None,
    engine: dict[str, Any] | None = None,
) -> Path:
    def val(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)

    lines = []
    if engine:
        lines.append("[engine]")
        lines += [f"{k} = {val(v)}" for k, v in engine.items()]
    outputs = [{"name": "radar", "kind": "udp", "host": "127.0.0.1", "port": consumer_port,
                "rate_hz": 10, "sentences": ["HDT", "THS"]}, *(extra_outputs or [])]  # fmt: skip
    for table, items in (("sources", sources), ("outputs", outputs)):
        for item in items:
            lines.append(f"[[{table}]]")
            lines += [f"{k} = {val(v)}" for k, v in item.items()]
    path = tmp / "faults.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def tcp_sources(devices: Devices, **kw: Any) -> list[dict[str, Any]]:
    return [
        {"name": role, "role": role, "kind": "tcp", "host": "127.0.0.1", "port": port,
         "no_data_timeout_s": 2, **kw}
        for role, port in devices.ports.items()
    ]  # fmt: skip


@contextlib.contextmanager
def running(tmp: Path, cfg: Path) -> Iterator[tuple[Server, Callable[[str], Any]]]:
    with serve(tmp, scenario=None, args=("--config", str(cfg))) as s:
        headers = {"Authorization": f"Bearer {s.token('read')}"}

        def get(path: str) -> Any:
            r = httpx.get(s.base + path, headers=headers, timeout=10)
            r.raise_for_status()
            return r.json()

        yield s, get


def status_of(get: Callable[[str], Any]) -> dict[str, Any]:
    st: dict[str, Any] = get("/api/v1/status")
    assert st["engine_errors"] == 0
    return st


def wait_applied(get: Callable[[str], Any], timeout_s: float = 20.0) -> dict[str, Any]:
    def applied() -> dict[str, Any] | None:
        st = status_of(get)
        a = st["applied"]
        return st if a is not None and not a["stale"] and st["heading"]["mode"] == "A" else None

    st: dict[str, Any] = wait_until(applied, timeout_s, step_s=0.1)
    assert abs(st["applied"]["value_deg"] - (-COMPASS_ERROR)) < 0.05
    return st


def wait_mid_window(get: Callable[[str], Any], timeout_s: float = 10.0) -> dict[str, Any]:
    """A status taken while a pointing window is partly filled (3 to 7 of 10 samples)."""

    def mid() -> dict[str, Any] | None:
        st = status_of(get)
        return st if 3 <= st["window"]["fill"] <= 7 and st["blocking"] is None else None

    result: dict[str, Any] = wait_until(mid, timeout_s, step_s=0.02)
    return result


# --------------------------------------------------------------------------------------------
# the tests


def test_serial_compass_unplugged_and_plugged_back_at_the_same_path(tmp_path: Path) -> None:
    link = tmp_path / "compass"
    master, slave = os.openpty()
    tty.setraw(slave)
    link.symlink_to(os.ttyname(slave))
    consumer = Consumer()
    devices = Devices(roles=("compass",))
    devices.kill("compass")  # no TCP compass: it writes to the pty
    devices.compass_fd = master
    devices.start()
    source = {"name": "compass", "role": "compass", "kind": "serial", "device": str(link),
              "baudrate": 38400, "no_data_timeout_s": 2}  # fmt: skip
    try:
        with running(tmp_path, config(tmp_path, [source], consumer.port)) as (_, get):
            wait_until(lambda: 97.5 in consumer.headings(), 10)
            assert status_of(get)["sources"]["compass"]["connects"] == 1
            # unplug: the device node disappears and the port dies under the reader
            mark = consumer.mark()
            devices.compass_fd = None
            link.unlink()
            os.close(master)
            os.close(slave)
            wait_until(lambda: status_of(get)["sources"]["compass"]["state"] != "up", 5)
            wait_until(lambda: "V" in consumer.ths_modes(mark), 5)  # no compass: not valid
            # plug back in: a new device at the same path, now reading 93.0
            master, slave = os.openpty()
            tty.setraw(slave)
            devices.state.compass_deg = 93.0
            link.symlink_to(os.ttyname(slave))
            devices.compass_fd = master
            wait_until(lambda: 93.0 in consumer.headings(mark), 5)
            st = status_of(get)
            assert st["sources"]["compass"]["state"] == "up"
            assert st["sources"]["compass"]["connects"] == 2
            assert st["heading"]["heading_deg"] == 93.0
            # the consumer was never left without a sentence for long
            assert consumer.max_gap_s(mark) < MAX_GAP_S
    finally:
        devices.close()
        consumer.close()
        for fd in (master, slave):
            with contextlib.suppress(OSError):
                os.close(fd)


def test_tcp_device_server_killed_and_restarted_on_the_same_port(tmp_path: Path) -> None:
    consumer = Consumer()
    devices = Devices(roles=("compass",)).start()
    try:
        cfg = config(tmp_path, tcp_sources(devices), consumer.port)
        with running(tmp_path, cfg) as (_, get):
            wait_until(lambda: 97.5 in consumer.headings(), 10)
            port = devices.ports["compass"]
            mark = consumer.mark()
            devices.kill("compass")
            wait_until(lambda: status_of(get)["sources"]["compass"]["state"] != "up", 5)
            wait_until(lambda: "V" in consumer.ths_modes(mark), 5)
            time.sleep(1.0)  # down for a while: the source retries with backoff meanwhile
            devices.state.compass_deg = 91.0
            devices.listen("compass", port)
            wait_until(lambda: 91.0 in consumer.headings(mark), 8)
            st = status_of(get)["sources"]["compass"]
            assert st["state"] == "up" and st["connects"] == 2
            assert consumer.max_gap_s(mark) < MAX_GAP_S
    finally:
        devices.close()
        consumer.close()


def test_tcp_consumer_killed_and_a_new_one_served(tmp_path: Path) -> None:
    consumer = Consumer()
    devices = Devices(roles=("compass",)).start()
    out_port = free_port()
    tcp_out = {"name": "fire-control", "kind": "tcp-server", "host": "127.0.0.1",
               "port": out_port, "rate_hz": 10, "sentences": ["HDT"]}  # fmt: skip
    try:
        cfg = config(tmp_path, tcp_sources(devices), consumer.port, extra_outputs=[tcp_out])
        with running(tmp_path, cfg) as (_, get):
            c1 = socket.create_connection(("127.0.0.1", out_port), timeout=5)
            assert b"HDT,97.50" in _read_until(c1, b"HDT,97.50", 5)
            mark = consumer.mark()
            # killed: a reset, no goodbye
            c1.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, b"\x01\x00\x00\x00\x00\x00\x00\x00")
            c1.close()
            time.sleep(0.5)
            devices.state.compass_deg = 95.0
            c2 = socket.create_connection(("127.0.0.1", out_port), timeout=5)
            assert b"HDT,95.00" in _read_until(c2, b"HDT,95.00", 5)
            c2.close()
            out = status_of(get)["outputs"]["fire-control"]
            assert out["accepted"] == 2
            assert consumer.max_gap_s(mark) < MAX_GAP_S  # the other consumer never noticed
    finally:
        devices.close()
        consumer.close()


def _read_until(sock: socket.socket, needle: bytes, timeout_s: float) -> bytes:
    buf = b""
    deadline = time.monotonic() + timeout_s
    while needle not in buf and time.monotonic() < deadline:
        sock.settimeout(max(0.05, deadline - time.monotonic()))
        with contextlib.suppress(TimeoutError):
            data = sock.recv(4096)
            if not data:
                break
            buf += data
    return buf


def _fault_mid_window(
    tmp_path: Path, inject: Callable[[DeviceState], None], clear: Callable[[DeviceState], None],
    gates: set[str], grace_windows: int,
) -> None:  # fmt: skip
    consumer = Consumer()
    devices = Devices().start()
    try:
        cfg = config(tmp_path, tcp_sources(devices), consumer.port, engine=FAST_ENGINE)
        with running(tmp_path, cfg) as (_, get):
            wait_applied(get)
            before = wait_mid_window(get)
            results_before = before["counts"]["results"]
            mark = consumer.mark()
            inject(devices.state)
            # the window that saw the fault is dropped, and the gate says why
            st = wait_until(
                lambda: (s := status_of(get))["blocking"] is not None
                and s["blocking"]["gate"] in gates and s["window"]["fill"] == 0 and s,
                5, step_s=0.02,
            )  # fmt: skip
            # results from windows that closed before the fault counted (a GPS fix is good for
            # fix_max_age_s after its last report; a lock is needed on every sample)
            assert st["counts"]["results"] <= results_before + grace_windows
            results_at_fault = st["counts"]["results"]
            time.sleep(2.0)
            during = status_of(get)
            assert during["counts"]["results"] == results_at_fault  # nothing made while faulty
            assert during["window"]["fill"] == 0
            # the applied correction stays in use: the corrected heading keeps going out
            assert during["applied"] is not None
            assert abs(during["applied"]["value_deg"] - (-COMPASS_ERROR)) < 0.05
            hs = consumer.headings(mark)
            assert hs and all(abs(h - TRUE_HEADING) < 0.06 for h in hs)
            assert "V" not in consumer.ths_modes(mark)
            assert consumer.max_gap_s(mark) < MAX_GAP_S
            # and calibration resumes when the fault clears
            clear(devices.state)
            wait_until(lambda: status_of(get)["counts"]["results"] > results_at_fault, 10)
    finally:
        devices.close()
        consumer.close()


def test_gps_fix_lost_mid_window(tmp_path: Path) -> None:
    def lose(s: DeviceState) -> None:
        s.gps_fix = False

    def regain(s: DeviceState) -> None:
        s.gps_fix = True

    # the last fix stays usable for fix_max_age_s (2 s here: two 1-s windows) after it was
    # reported, then the gate blocks
    _fault_mid_window(tmp_path, lose, regain, {"no_fix", "fix_stale"}, grace_windows=3)


def test_acu_lock_lost_mid_window(tmp_path: Path) -> None:
    def lose(s: DeviceState) -> None:
        s.acu_locked = False

    def regain(s: DeviceState) -> None:
        s.acu_locked = True

    # the window holding unlocked samples never closes: at most the one that was open already
    # has closed before the first unlocked sample arrived
    _fault_mid_window(tmp_path, lose, regain, {"acu_not_locked"}, grace_windows=1)
