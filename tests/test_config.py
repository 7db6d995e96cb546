"""Configuration: TOML + SATCOMPASS_* environment, validated up front with one-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.config import (
    Config,
    ConfigError,
    GpsdSourceConfig,
    SeaTelSourceConfig,
    SerialSourceConfig,
    UdpSourceConfig,
    load_config,
)
from app.devices import build_sources
from app.devices.acu import PollSource
from app.devices.gpsd import GpsdSource
from app.devices.serial_port import SerialSource
from app.devices.tcp import TcpClientSource
from app.satellites import DEFAULT_SATELLITE
from tests.conftest import ROOT


@pytest.fixture(autouse=True)
def _clean_env(monkeypatch: pytest.MonkeyPatch) -> None:
    import os

    for k in list(os.environ):
        if k.upper().startswith("SATCOMPASS_"):
            monkeypatch.delenv(k)


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "satcompass.toml"
    p.write_text(text)
    return p


def error_of(tmp_path: Path, text: str) -> str:
    with pytest.raises(ConfigError) as e:
        load_config(write(tmp_path, text))
    msg = str(e.value)
    assert "\n" not in msg
    return msg


SERIAL = '[[sources]]\nname = "compass"\nrole = "compass"\nkind = "serial"\ndevice = "/dev/x"\n'
ACU_TCP = '[[sources]]\nname = "acu"\nrole = "acu"\nkind = "tcp"\nhost = "h"\nport = 4001\n'


def test_defaults_without_a_file() -> None:
    cfg = load_config(None)
    assert cfg.server.host == "127.0.0.1" and cfg.server.port == 8000
    assert cfg.store.db == "var/satcompass.db"
    assert cfg.satellite.satellite == DEFAULT_SATELLITE
    assert cfg.method == "look" and cfg.approval == "auto"
    assert cfg.engine == {} and cfg.sources == [] and cfg.outputs == []


def test_the_documented_example_loads_and_builds_sources() -> None:
    cfg = load_config(ROOT / "docs" / "example.toml")
    assert [s.name for s in cfg.sources] == ["compass", "gps", "acu"]
    compass = cfg.source("compass")
    assert isinstance(compass, SerialSourceConfig) and compass.baudrate == 38400
    assert compass.no_data_timeout_s == 5
    assert [o.name for o in cfg.outputs] == ["radar", "fire-control", "acu-heading"]
    radar = cfg.outputs[0]
    assert radar.talker == "HE" and radar.sentences == ["HDT", "THS"]
    assert radar.pass_through == ["GGA", "RMC"] and radar.rate_hz == 10
    assert cfg.outputs[2].to_acu == "acu" and cfg.outputs[2].kind is None
    sources = build_sources(cfg.sources, lambda r: None)
    assert [type(s) for s in sources] == [SerialSource, GpsdSource, TcpClientSource]
    assert [s.role for s in sources] == ["compass", "gps", "acu"]


def test_every_kind_parses_with_its_defaults(tmp_path: Path) -> None:
    cfg = load_config(
        write(
            tmp_path,
            SERIAL
            + '[[sources]]\nname = "g"\nrole = "gps"\nkind = "gpsd"\n'
            + '[[sources]]\nname = "u"\nrole = "acu"\nkind = "udp"\nport = 10110\n'
            + 'group = "239.192.0.1"\nreply_to = "10.0.0.9:10111"\n'
            + '[[sources]]\nname = "srv"\nrole = "acu"\nkind = "tcp-server"\nport = 5000\n'
            + '[[sources]]\nname = "log"\nkind = "log"\npath = "x.log"\nspeed = 4\n'
            + '[[sources]]\nname = "dac"\nkind = "seatel"\ndevice = "/dev/y"\nlock_threshold = 9\n',
        )
    )
    serial, gpsd, udp, srv, log, dac = cfg.sources
    assert isinstance(serial, SerialSourceConfig)
    assert (serial.baudrate, serial.bytesize, serial.parity, serial.stopbits) == (4800, 8, "N", 1)
    assert serial.max_len == 256 and serial.no_data_timeout_s == 10 and not serial.allow_no_checksum
    assert isinstance(gpsd, GpsdSourceConfig) and (gpsd.host, gpsd.port) == ("127.0.0.1", 2947)
    assert isinstance(udp, UdpSourceConfig) and udp.reply_address == ("10.0.0.9", 10111)
    assert srv.kind == "tcp-server" and srv.host == "0.0.0.0"
    assert log.kind == "log" and log.role is None
    assert isinstance(dac, SeaTelSourceConfig) and dac.role == "acu" and dac.baudrate == 9600
    built = build_sources(cfg.sources, lambda r: None)
    assert isinstance(built[-1], PollSource) and built[-1].health()["kind"] == "seatel"


def test_environment_overrides_the_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = write(tmp_path, '[server]\nport = 8000\nhost = "0.0.0.0"\n[engine]\nwindow_s = 10\n')
    monkeypatch.setenv("SATCOMPASS_SERVER__PORT", "9001")
    monkeypatch.setenv("SATCOMPASS_SATELLITE__NAME", "KS6")
    monkeypatch.setenv("SATCOMPASS_ENGINE__WINDOW_S", "12")
    monkeypatch.setenv("SATCOMPASS_ENGINE__STRICT", "true")
    monkeypatch.setenv("SATCOMPASS_ENGINE__LABEL", "site-a")
    monkeypatch.setenv("SATCOMPASS_METHOD", "vincenty")
    monkeypatch.setenv("SATCOMPASS_CONFIG", "/elsewhere.toml")  # not a key: ignored
    cfg = load_config(path)
    assert cfg.server.port == 9001 and cfg.server.host == "0.0.0.0"
    assert cfg.satellite.satellite.name == "Koreasat 6"
    assert cfg.engine == {"window_s": 12, "strict": True, "label": "site-a"}
    assert cfg.method == "vincenty"


def test_sources_as_json_in_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SATCOMPASS_SOURCES", '[{"name": "g", "role": "gps", "kind": "gpsd"}]')
    cfg = load_config(None)
    assert isinstance(cfg.sources[0], GpsdSourceConfig)
    monkeypatch.setenv("SATCOMPASS_SOURCES", '[{"name": ')
    with pytest.raises(ConfigError, match=r"^environment: .*sources"):
        load_config(None)


def test_satellite_as_longitude(tmp_path: Path) -> None:
    cfg = load_config(write(tmp_path, "[satellite]\nname = 116.5\n"))
    assert cfg.satellite.satellite.lon_deg == 116.5


def test_engine_table_keeps_scalars(tmp_path: Path) -> None:
    cfg = load_config(write(tmp_path, '[engine]\na = 1\nb = 0.5\nc = "x"\nd = false\n'))
    assert cfg.engine == {"a": 1, "b": 0.5, "c": "x", "d": False}
    assert type(cfg.engine["a"]) is int and type(cfg.engine["d"]) is bool


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (SERIAL + "baudrate = 4801\n", "sources[0].baudrate: 4801 is not a standard baud rate"),
        (SERIAL + "parity = 'X'\n", "sources[0].parity: Input should be 'N', 'E', 'O', 'M' or 'S'"),
        (SERIAL + "stopbits = 3\n", "sources[0].stopbits: 3 stop bits: must be 1, 1.5 or 2"),
        (SERIAL + "bytesize = 9\n", "sources[0].bytesize: Input should be 5, 6, 7 or 8"),
        (SERIAL + "baud = 4800\n", "sources[0].baud: unknown key"),
        (
            SERIAL + "max_len = 8\n",
            "sources[0].max_len: Input should be greater than or equal to 16",
        ),
        (SERIAL + "no_data_timeout_s = -1\n", "sources[0].no_data_timeout_s:"),
        (SERIAL.replace('device = "/dev/x"\n', ""), "sources[0].device: required"),
        (SERIAL.replace('role = "compass"', 'role = "radar"'), "sources[0].role: Input should be"),
        (
            SERIAL.replace('name = "compass"', 'name = "a b"'),
            "sources[0].name: String should match",
        ),
        (
            SERIAL.replace('kind = "serial"', 'kind = "can"'),
            "sources[0].kind: 'can' is not one of serial, tcp",
        ),
        (SERIAL.replace('kind = "serial"\n', ""), "sources[0].kind: required"),
        (SERIAL + SERIAL, "sources[1].name: 'compass' is used twice"),
        (
            ACU_TCP.replace("port = 4001", "port = 70000"),
            "sources[0].port: Input should be less than or equal to 65535 (got 70000)",
        ),
        (ACU_TCP.replace('host = "h"\n', ""), "sources[0].host: required"),
        (
            '[[sources]]\nname = "g"\nrole = "acu"\nkind = "gpsd"\n',
            "sources[0].role: a gpsd source gives positions",
        ),
        (
            '[[sources]]\nname = "u"\nrole = "gps"\nkind = "udp"\nport = 1\ngroup = "10.0.0.1"\n',
            "sources[0].group: '10.0.0.1' is not an IPv4 multicast address",
        ),
        (
            '[[sources]]\nname = "u"\nrole = "gps"\nkind = "udp"\nport = 1\nreply_to = "nohost"\n',
            "sources[0].reply_to: 'nohost' is not host:port",
        ),
        (
            '[[sources]]\nname = "l"\nkind = "log"\npath = "x"\nspeed = 0\n',
            "sources[0].speed: Input should be greater than 0",
        ),
        (
            '[[sources]]\nname = "d"\nkind = "seatel"\ndevice = "/dev/y"\n',
            "sources[0].lock_threshold: required",
        ),
        (
            '[[sources]]\nname = "d"\nkind = "seatel"\ndevice = "/dev/y"\nhost = "h"\nport = 1\nlock_threshold = 1\n',
            "sources[0]: give either device (serial), or host and port (TCP)",
        ),
        (
            '[[sources]]\nname = "d"\nkind = "seatel"\nrole = "gps"\ndevice = "/dev/y"\nlock_threshold = 1\n',
            "sources[0].role: a seatel source is an acu",
        ),
        (
            '[[outputs]]\nname = "o"\n',
            "outputs[0]: needs a kind (serial, udp, tcp-server) or to_acu",
        ),
        ('[[outputs]]\nname = "o"\nkind = "serial"\n', "outputs[0]: a serial output needs device"),
        (
            '[[outputs]]\nname = "o"\nkind = "udp"\nhost = "h"\n',
            "outputs[0]: a udp output needs host and port",
        ),
        (
            '[[outputs]]\nname = "o"\nkind = "tcp-server"\n',
            "outputs[0]: a tcp-server output needs port",
        ),
        (
            '[[outputs]]\nname = "o"\nkind = "udp"\nhost = "h"\nport = 1\ntalker = "he"\n',
            "outputs[0].talker: String should match pattern",
        ),
        (
            '[[outputs]]\nname = "o"\nkind = "udp"\nhost = "h"\nport = 1\nsentences = ["HDM"]\n',
            "outputs[0].sentences[0]: Input should be 'HDT' or 'THS'",
        ),
        (
            '[[outputs]]\nname = "o"\nkind = "udp"\nhost = "h"\nport = 1\nsentences = ["HDT", "HDT"]\n',
            "outputs[0].sentences: lists a sentence twice",
        ),
        (
            '[[outputs]]\nname = "o"\nkind = "udp"\nhost = "h"\nport = 1\nrate_hz = 0\n',
            "outputs[0].rate_hz: Input should be greater than 0",
        ),
        (
            '[[outputs]]\nname = "o"\nkind = "udp"\nhost = "h"\nport = 1\nsentences = []\n',
            "outputs[0]: sends nothing",
        ),
        (
            '[[outputs]]\nname = "o"\nto_acu = "acu"\nkind = "udp"\n',
            "outputs[0]: give either kind or to_acu, not both",
        ),
        (
            ACU_TCP + '[[outputs]]\nname = "o"\nto_acu = "acu2"\n',
            "outputs[0].to_acu: no source named 'acu2'",
        ),
        (
            SERIAL + '[[outputs]]\nname = "o"\nto_acu = "compass"\n',
            "outputs[0].to_acu: source 'compass' has role compass, not acu",
        ),
        (
            '[[sources]]\nname = "l"\nrole = "acu"\nkind = "log"\npath = "x"\n[[outputs]]\nname = "o"\nto_acu = "l"\n',
            "outputs[0].to_acu: source 'l' (log) cannot be written to",
        ),
        ('method = "flat"\n', "method: Input should be 'look', 'geodesic', 'vincenty' or 'sphere'"),
        ('approval = "maybe"\n', "approval: Input should be 'auto' or 'manual'"),
        ("[server]\nport = -1\n", "server.port: Input should be greater than or equal to 0"),
        (
            "[satellite]\nname = 'Nowhere-1'\n",
            "satellite.name: satellite 'Nowhere-1': not a catalog name",
        ),
        ("[engine]\nwindow = [1, 2]\n", "engine.window: must be a number, a string or a boolean"),
        ("[engine.sub]\nx = 1\n", "engine.sub: must be a number, a string or a boolean"),
        ("surprise = 1\n", "surprise: unknown key"),
        ("[store]\npath = 'x.db'\n", "store.path: unknown key"),
    ],
)
def test_bad_config_is_one_line_naming_the_key(tmp_path: Path, text: str, expected: str) -> None:
    msg = error_of(tmp_path, text)
    assert msg.startswith(expected), msg


def test_several_errors_are_joined_on_one_line(tmp_path: Path) -> None:
    msg = error_of(tmp_path, SERIAL + "baudrate = 1\nparity = 'Q'\n")
    assert msg.startswith("sources[0].baudrate: ")
    assert "; sources[0].parity: " in msg


def test_toml_syntax_error_names_the_file_and_line(tmp_path: Path) -> None:
    msg = error_of(tmp_path, "[server]\nport = = 1\n")
    assert msg.startswith(f"{tmp_path / 'satcompass.toml'}: not valid TOML: ")
    assert "line 2" in msg


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"nope\.toml: no such file$"):
        load_config(tmp_path / "nope.toml")


def test_config_can_be_built_in_code() -> None:
    cfg = Config(sources=[{"name": "g", "role": "gps", "kind": "gpsd"}])  # type: ignore[list-item]
    assert cfg.sources[0].kind == "gpsd"


def test_the_minimal_file_in_the_documentation_loads(tmp_path: Path) -> None:
    text = (ROOT / "docs" / "configuration.md").read_text()
    block = text.split("```toml\n", 1)[1].split("```", 1)[0]
    cfg = load_config(write(tmp_path, block))
    assert [s.kind for s in cfg.sources] == ["serial", "gpsd", "tcp"]
    assert cfg.outputs[0].sentences == ["HDT", "THS"] and cfg.outputs[0].talker == "HE"
