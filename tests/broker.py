"""A real MQTT broker for the tests: Debian's mosquitto, on a free port of 127.0.0.1.

Authentication is on (a password file made with ``mosquitto_passwd``; anonymous clients are
refused), persistence is on (in the broker's own temporary directory), so a broker that is
stopped and started again keeps its retained messages and the QoS 1 messages queued for a
persistent session, as a real one does. ``tls=True`` adds a TLS listener with a throw-away CA
and server certificate made by ``openssl`` (the client trusts ``ca_file``).
"""

from __future__ import annotations

import getpass
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from tests.conftest import free_port

MOSQUITTO = shutil.which("mosquitto") or "/usr/sbin/mosquitto"
USER = "truck"
PASSWORD = "broker-password-1"


class Broker:
    def __init__(self, *, tls: bool = False) -> None:
        self.dir = Path(tempfile.mkdtemp(prefix="satcompass-mosquitto-"))
        self.port = free_port()
        self.tls = tls
        self.proc: subprocess.Popen[bytes] | None = None
        (self.dir / "data").mkdir()
        pw = self.dir / "passwd"
        subprocess.run(
            ["mosquitto_passwd", "-b", "-c", str(pw), USER, PASSWORD],
            check=True, capture_output=True, timeout=30,
        )  # fmt: skip
        lines = [
            # as root, mosquitto drops to user "mosquitto", who cannot read our 0700 directory
            f"user {getpass.getuser()}",
            f"listener {self.port} 127.0.0.1",
            "allow_anonymous false",
            f"password_file {pw}",
            "persistence true",
            f"persistence_location {self.dir / 'data'}/",
            "autosave_interval 1",
            f"log_dest file {self.dir / 'mosquitto.log'}",
            "log_type error",
            "log_type warning",
            "log_type notice",
            "max_queued_messages 100000",
        ]
        if tls:
            self._make_certs()
            lines += [
                f"cafile {self.ca_file}",
                f"certfile {self.dir / 'server.crt'}",
                f"keyfile {self.dir / 'server.key'}",
            ]
        (self.dir / "mosquitto.conf").write_text("\n".join(lines) + "\n", encoding="utf-8")
        pw.chmod(0o600)

    @property
    def url(self) -> str:
        return f"{'mqtts' if self.tls else 'mqtt'}://127.0.0.1:{self.port}"

    @property
    def ca_file(self) -> Path:
        return self.dir / "ca.crt"

    def _make_certs(self) -> None:
        d = self.dir

        def ssl(*args: str) -> None:
            subprocess.run(["openssl", *args], check=True, capture_output=True, cwd=d, timeout=60)

        ssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", "/CN=test CA",
            "-keyout", "ca.key", "-out", "ca.crt")  # fmt: skip
        ssl("req", "-newkey", "rsa:2048", "-nodes", "-subj", "/CN=127.0.0.1",
            "-keyout", "server.key", "-out", "server.csr")  # fmt: skip
        (d / "san.ext").write_text("subjectAltName=IP:127.0.0.1\n", encoding="utf-8")
        ssl("x509", "-req", "-in", "server.csr", "-CA", "ca.crt", "-CAkey", "ca.key",
            "-CAcreateserial", "-days", "2", "-extfile", "san.ext", "-out", "server.crt")  # fmt: skip

    def start(self) -> None:
        self.proc = subprocess.Popen(
            [MOSQUITTO, "-c", str(self.dir / "mosquitto.conf")],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise AssertionError(f"mosquitto exited: {self.log()[-2000:]}")
            try:
                socket.create_connection(("127.0.0.1", self.port), timeout=0.5).close()
                return
            except OSError:
                time.sleep(0.05)
        raise AssertionError(f"mosquitto on port {self.port} not listening within 30 s")

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)  # saves its persistence file
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=15)
        self.proc = None

    def log(self) -> str:
        p = self.dir / "mosquitto.log"
        return p.read_text(errors="replace") if p.exists() else ""

    def close(self) -> None:
        self.stop()
        shutil.rmtree(self.dir, ignore_errors=True)


def vehicle_env(broker: Broker, vehicle: str = "truck-1", **more: str) -> dict[str, str]:
    """The environment that points a `satcompass serve` at this broker as `vehicle`."""
    env = {
        "SATCOMPASS_MQTT__URL": broker.url,
        "SATCOMPASS_MQTT__VEHICLE": vehicle,
        "SATCOMPASS_MQTT__USERNAME": USER,
        "SATCOMPASS_MQTT__PASSWORD": PASSWORD,
    }
    return env | {f"SATCOMPASS_MQTT__{k.upper()}": v for k, v in more.items()}


def running_broker() -> Iterator[Broker]:
    """A started broker for a fixture: ``yield from running_broker()``."""
    b = Broker()
    b.start()
    try:
        yield b
    finally:
        b.close()


class Collector:
    """A subscriber in its own thread (its own loop): every message under ``topic`` as
    (topic, decoded JSON or text, retained). A persistent session (fixed client id, no clean
    start) at QoS 1, so what arrives at the broker while the collector is away waits for it."""

    def __init__(self, broker: Broker, topic: str = "#", client_id: str = "test-collector",
                 delay_s: float = 0.0, **tls: object) -> None:  # fmt: skip
        import threading

        self.broker = broker
        self.topic = topic
        self.client_id = client_id
        self.tls = tls
        self.messages: list[tuple[str, object, bool]] = []
        self.sessions = 0
        self.delay_s = delay_s  # a slow consumer: this long per message
        self._lock = threading.Lock()
        self._stop: object = None
        self._thread = threading.Thread(target=self._main, daemon=True)
        self._ready = threading.Event()
        self._error: BaseException | None = None

    def __enter__(self) -> Collector:
        self._thread.start()
        if not self._ready.wait(30):
            raise AssertionError(f"collector did not subscribe within 30 s: {self._error!r}")
        if self._error is not None and not self.sessions:
            raise self._error
        return self

    def __exit__(self, *exc: object) -> None:

        loop, stop = self._stop  # type: ignore[misc]
        loop.call_soon_threadsafe(stop.set)
        self._thread.join(15)

    def _main(self) -> None:
        import asyncio
        import json

        import aiomqtt

        async def session(stop: asyncio.Event) -> None:
            async with aiomqtt.Client(
                "127.0.0.1", self.broker.port, username=USER, password=PASSWORD,
                identifier=self.client_id, clean_session=False, **self.tls,  # type: ignore[arg-type]
            ) as c:  # fmt: skip
                await c.subscribe(self.topic, qos=1)
                self._ready.set()
                self.sessions += 1

                async def read() -> None:
                    async for m in c.messages:
                        raw = m.payload
                        try:
                            value: object = json.loads(raw)  # type: ignore[arg-type]
                        except (ValueError, TypeError):
                            value = raw.decode() if isinstance(raw, bytes) else raw
                        if self.delay_s:
                            await asyncio.sleep(self.delay_s)
                        with self._lock:
                            self.messages.append((str(m.topic), value, bool(m.retain)))

                reader = asyncio.ensure_future(read())
                waiter = asyncio.ensure_future(stop.wait())
                await asyncio.wait({reader, waiter}, return_when=asyncio.FIRST_COMPLETED)
                for t in (reader, waiter):
                    t.cancel()
                if reader.done() and not reader.cancelled() and reader.exception():
                    raise reader.exception()  # type: ignore[misc]

        async def run() -> None:
            stop = asyncio.Event()
            self._stop = (asyncio.get_running_loop(), stop)
            while not stop.is_set():  # reconnect (the broker may be stopped and started)
                try:
                    await session(stop)
                except aiomqtt.MqttError as e:
                    self._error = e
                    await asyncio.sleep(0.2)
                except BaseException as e:
                    self._error = e
                    self._ready.set()
                    return

        asyncio.run(run())

    def of(self, suffix: str) -> list[object]:
        with self._lock:
            return [v for t, v, _ in self.messages if t.endswith("/" + suffix)]

    def seqs(self, *kinds: str) -> list[int]:
        """The seq of every event message of these kinds, in arrival order (duplicates kept)."""
        suffixes = tuple("/" + k for k in kinds)
        with self._lock:
            return [
                v["seq"]
                for t, v, _ in self.messages
                if t.endswith(suffixes) and isinstance(v, dict) and isinstance(v.get("seq"), int)
            ]
