"""`satcompass record`, run as a real process against devices on 127.0.0.1."""

from __future__ import annotations

import asyncio
import os
import signal
import sys
import time
from pathlib import Path

from app.nmea.build import encode_line, hdg, hdt
from app.nmea.logfile import LogRecord, iter_log
from tests.conftest import ROOT, run


class Talker:
    """A TCP device server that sends a numbered heading every 20 ms to whoever connects."""

    def __init__(self, talker: str) -> None:
        self.talker = talker
        self.sent: list[str] = []
        self.server: asyncio.Server | None = None

    async def start(self) -> int:
        self.server = await asyncio.start_server(self._conn, "127.0.0.1", 0)
        return int(self.server.sockets[0].getsockname()[1])

    async def _conn(self, r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
        i = 0
        try:
            while True:
                line = (
                    hdg(float(i % 360), 0.0, None, self.talker)
                    if self.talker == "II"
                    else hdt(float(i % 360), self.talker)
                )
                w.write(encode_line(line))
                self.sent.append(line)
                i += 1
                await w.drain()
                await asyncio.sleep(0.02)
        except (ConnectionError, OSError):
            pass

    async def close(self) -> None:
        assert self.server is not None
        self.server.close()


def config(tmp_path: Path, compass_port: int, acu_port: int) -> Path:
    cfg = tmp_path / "record.toml"
    cfg.write_text(
        f"""
[[sources]]
name = "compass"
role = "compass"
kind = "tcp"
host = "127.0.0.1"
port = {compass_port}

[[sources]]
name = "acu"
role = "acu"
kind = "tcp"
host = "127.0.0.1"
port = {acu_port}
"""
    )
    return cfg


async def satcompass(*args: str) -> asyncio.subprocess.Process:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "app.cli",
        *args,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE,
        env=env,
        cwd=str(ROOT),
    )


def records(path: Path) -> list[LogRecord]:
    out = []
    for r in iter_log(path.read_text().splitlines()):
        assert isinstance(r, LogRecord), r
        out.append(r)
    return out


def test_record_for_a_duration_writes_a_replayable_log(tmp_path: Path) -> None:
    async def main() -> None:
        compass, acu = Talker("II"), Talker("HE")
        cfg = config(tmp_path, await compass.start(), await acu.start())
        out = tmp_path / "out.log"
        try:
            proc = await satcompass(
                "record", "--config", str(cfg), "--out", str(out), "--duration", "1.0"
            )
            _, err = await asyncio.wait_for(proc.communicate(), 120)
        finally:
            await compass.close()
            await acu.close()
        assert proc.returncode == 0, err
        recs = records(out)
        by_channel = {c: [r.sentence for r in recs if r.channel == c] for c in ("compass", "acu")}
        assert len(by_channel["compass"]) >= 5 and len(by_channel["acu"]) >= 5
        # exactly what the devices sent, in order, without CR LF
        assert by_channel["compass"] == compass.sent[: len(by_channel["compass"])]
        assert by_channel["acu"] == acu.sent[: len(by_channel["acu"])]
        ts = [r.t for r in recs]
        assert ts == sorted(ts) and abs(ts[-1] - time.time()) < 30
        assert out.read_text().startswith("# satcompass record")
        assert b"lines (acu " in err and str(out).encode() in err

    run(main, timeout=15)


def test_record_flushes_as_it_goes_and_stops_cleanly_on_ctrl_c(tmp_path: Path) -> None:
    async def main() -> None:
        compass, acu = Talker("II"), Talker("HE")
        cfg = config(tmp_path, await compass.start(), await acu.start())
        out = tmp_path / "out.log"
        proc = await satcompass("record", "--config", str(cfg), "--out", str(out))
        try:
            t0 = time.monotonic()
            # lines appear in the file while it is still running
            while not (out.exists() and len(out.read_text().splitlines()) >= 6):
                assert time.monotonic() - t0 < 120, "nothing flushed"
                await asyncio.sleep(0.05)
            assert proc.returncode is None
            proc.send_signal(signal.SIGINT)
            _, err = await asyncio.wait_for(proc.communicate(), 120)
        finally:
            if proc.returncode is None:
                proc.kill()
            await compass.close()
            await acu.close()
        assert proc.returncode == 0, err
        assert b"Traceback" not in err
        assert len(records(out)) >= 5

    run(main, timeout=15)


def test_record_bad_config_is_a_one_line_error_naming_the_key(tmp_path: Path) -> None:
    async def main() -> None:
        cfg = tmp_path / "bad.toml"
        cfg.write_text(
            '[[sources]]\nname = "c"\nrole = "compass"\nkind = "serial"\ndevice = "/dev/x"\nbaudrate = 4801\n'
        )
        proc = await satcompass("record", "--config", str(cfg), "--out", str(tmp_path / "o.log"))
        _, err = await asyncio.wait_for(proc.communicate(), 120)
        assert proc.returncode == 2
        lines = err.decode().strip().splitlines()
        assert len(lines) == 1
        assert lines[0].startswith("satcompass record: sources[0].baudrate: 4801 is not a standard")
        empty = tmp_path / "empty.toml"
        empty.write_text("")
        proc = await satcompass("record", "--config", str(empty), "--out", str(tmp_path / "o.log"))
        _, err = await asyncio.wait_for(proc.communicate(), 120)
        assert proc.returncode == 2 and b"no [[sources]]" in err
        proc = await satcompass(
            "record", "--config", str(empty), "--out", str(tmp_path / "o.log"), "--duration", "-1"
        )
        _, err = await asyncio.wait_for(proc.communicate(), 120)
        assert proc.returncode == 2 and b"--duration" in err

    run(main, timeout=15)
