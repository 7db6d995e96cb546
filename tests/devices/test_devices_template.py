"""The template driver (app/devices/_template.py) is a working source kind that is not
registered, and a driver whose model names another kind is refused when it is declared."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

import pytest

from app.config import ConfigError, load_config
from app.devices._template import DRIVER, TemplateSource, TemplateSourceConfig
from app.devices.base import Received
from app.devices.driver import Driver
from app.devices.factory import DRIVERS
from app.nmea.build import encode_line, hdt
from app.nmea.sentences import HDT


async def until(cond: Callable[[], bool], within: float = 5.0) -> None:
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > within:
            raise AssertionError(f"condition not met within {within} s")
        await asyncio.sleep(0.01)


def test_the_template_builds_a_source_that_greets_its_device_and_delivers_its_lines() -> None:
    async def main() -> None:
        greeted = asyncio.Event()
        writers: list[asyncio.StreamWriter] = []

        async def device(r: asyncio.StreamReader, w: asyncio.StreamWriter) -> None:
            writers.append(w)
            if await r.readline() == b"START\r\n":
                greeted.set()
                w.write(encode_line(hdt(123.4, "HE")))
            await r.read()

        server = await asyncio.start_server(device, "127.0.0.1", 0)
        port = int(server.sockets[0].getsockname()[1])
        cfg = TemplateSourceConfig.model_validate(
            {"name": "gyro", "role": "compass", "kind": "template", "host": "127.0.0.1",
             "port": port, "hello": "START"}
        )  # fmt: skip
        got: list[Received] = []
        src = DRIVER.from_config(cfg, got.append, {})
        assert isinstance(src, TemplateSource)
        src.start()
        try:
            await until(lambda: len(got) == 1)
            assert greeted.is_set()
            assert isinstance(got[0].result, HDT) and got[0].result.heading_deg == 123.4
            assert src.health()["detail"]["address"] == f"127.0.0.1:{port}"
        finally:
            await src.stop()
            for w in writers:
                w.close()
            server.close()
            await server.wait_closed()

    asyncio.run(asyncio.wait_for(main(), timeout=15))


def test_the_template_kind_is_not_a_valid_configuration(tmp_path: object) -> None:
    assert DRIVER not in DRIVERS
    path = f"{tmp_path}/t.toml"
    with open(path, "w") as f:
        f.write('[[sources]]\nname = "x"\nrole = "compass"\nkind = "template"\n')
    with pytest.raises(ConfigError, match=r"sources\[0\]\.kind: 'template' is not one of serial"):
        load_config(path)


def test_a_driver_whose_model_names_another_kind_is_refused() -> None:
    with pytest.raises(TypeError, match="Literal\\['other'\\]"):
        Driver("other", TemplateSourceConfig, DRIVER.from_config, writable=False)
