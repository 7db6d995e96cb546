"""SNMP ACU source: the model (sans-I/O), the configuration, then the source against a real
net-snmp ``snmpd`` (Debian's) serving the values a test sets (tests/snmp_agent.py)."""

from __future__ import annotations

import asyncio
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from app.config import ConfigError, SnmpSourceConfig, load_config
from app.devices import build_source
from app.devices.base import Received, Source
from app.devices.snmp_model import ModelError, Rejected, builtin_models, load_model, parse_model
from app.nmea.build import encode_line, hdt
from app.nmea.sentences import PSATS
from tests import loggen
from tests.conftest import run, until
from tests.serving import serve, wait_until
from tests.snmp_agent import FIELD_OIDS, SNMPD, AcuAgent, tracking

PLAYPEN = load_model("playpen")
OID = {k: oid.lstrip(".") for k, (oid, _) in FIELD_OIDS.items()}


def raw(**over: object) -> dict[str, object]:
    """GET answer values (OID -> raw value) of a tracking ACU, as the source hands them on."""
    v = tracking(**over)
    return {
        OID[k]: (x.encode() if isinstance(x, str) else x) for k, x in v.items() if x is not None
    }


# ------------------------------------------------------------------------------------------------
# the model


def test_a_tracking_answer_becomes_one_psats_with_scaled_angles() -> None:
    s = PLAYPEN.status(raw(), lock_threshold=None)
    assert s == PSATS(
        time_s=None,
        mode="T",
        locked=True,
        sat_id="KS5",
        sat_lon_deg=113.0,
        az_rel_deg=123.4,
        az_true_deg=213.4,
        hdg_used_deg=90.0,
        el_deg=43.0,
        signal=2000.0,
    )
    assert s.pointing_rel_deg == 123.4


def test_mode_and_lock_values_are_mapped_and_west_longitudes_are_negative() -> None:
    s = PLAYPEN.status(raw(mode=2, lock=0, sat_lon=-305), lock_threshold=None)
    assert isinstance(s, PSATS)
    assert (s.mode, s.locked, s.sat_lon_deg) == ("S", False, -30.5)


def test_an_unmapped_mode_or_lock_is_a_reject_never_a_guess() -> None:
    assert PLAYPEN.status(raw(mode=9), None) == Rejected(
        "snmp.mode", "mode: raw value '9' is not mapped"
    )
    r = PLAYPEN.status(raw(lock=7), None)
    assert isinstance(r, Rejected) and r.reason == "snmp.value" and "lock" in r.detail


def test_out_of_range_or_non_numeric_values_are_rejects_naming_the_field() -> None:
    for over, field in [({"el": 1200}, "el"), ({"az_rel": 99999}, "az_rel")]:
        r = PLAYPEN.status(raw(**over), None)
        assert isinstance(r, Rejected) and r.reason == "snmp.value" and field in r.detail
    r = PLAYPEN.status(raw(az_true=b"north"), None)
    assert isinstance(r, Rejected) and r.detail.startswith("az_true:")


def test_objects_the_agent_lacks_are_absent_fields_and_a_missing_mode_is_a_reject() -> None:
    values = raw()
    del values[OID["az_true"]], values[OID["sat_id"]]
    values[OID["el"]] = None  # noSuchInstance
    s = PLAYPEN.status(values, None)
    assert isinstance(s, PSATS)
    assert (s.az_true_deg, s.sat_id, s.el_deg, s.az_rel_deg) == (None, None, None, 123.4)
    del values[OID["mode"]]
    assert PLAYPEN.status(values, None) == Rejected("snmp.missing", "mode: no value")


def test_a_model_without_a_lock_oid_derives_lock_from_the_signal() -> None:
    fields = {k: v for k, v in PLAYPEN.fields.items() if k != "lock"}
    m = parse_model(
        {k: {"oid": f.oid, "scale": f.scale, "values": dict(f.values)} for k, f in fields.items()},
        "nolock",
    )
    assert isinstance(s := m.status(raw(signal=1500), lock_threshold=1500), PSATS) and s.locked
    assert isinstance(s := m.status(raw(signal=1499), lock_threshold=1500), PSATS)
    assert not s.locked


def test_heading_is_written_in_the_models_units() -> None:
    assert PLAYPEN.heading_value(123.44) == 1234
    assert PLAYPEN.heading_value(359.96) == 0  # 3600 tenths is 0°: always 0..3599
    assert PLAYPEN.heading_value(-0.5) == 3595


def test_bad_models_and_overrides_say_which_key(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="needs a mode OID"):
        parse_model({"az_rel": "1.3.6.1.4.1.1.1.0"}, "m")
    with pytest.raises(ModelError, match="az_rel, or both"):
        parse_model({"mode": "1.3.6.1.4.1.1.1.0"}, "m")
    with pytest.raises(ModelError, match=r"az_rel\.oid: 'north' is not a numeric OID"):
        parse_model({"mode": "1.3.6.1.4.1.1.1.0", "az_rel": "north"}, "m")
    with pytest.raises(ModelError, match="not one of ISTBW"):
        parse_model(
            {"mode": {"oid": "1.3.6.1.4.1.1.1.0", "values": {"1": "X"}}, "az_rel": "1.3.6.1.1"},
            "m",
        )
    with pytest.raises(ModelError, match=r"oids\.azimuth: not a field"):
        PLAYPEN.with_oids({"azimuth": "1.3.6.1.4.1.1.1.0"})
    with pytest.raises(ModelError, match="no SNMP model 'intelian'"):
        load_model("intelian")
    bad = tmp_path / "m.toml"
    bad.write_text("mode = [", encoding="utf-8")
    with pytest.raises(ModelError, match=r"m\.toml"):
        load_model(str(bad))
    assert "playpen" in builtin_models()


def test_an_oid_override_replaces_one_oid_and_keeps_its_scale() -> None:
    m = PLAYPEN.with_oids({"az_rel": "1.3.6.1.4.1.8072.9999.9999.2.5.0"})
    assert m.fields["az_rel"].oid == "1.3.6.1.4.1.8072.9999.9999.2.5.0"
    assert m.fields["az_rel"].scale == 0.1
    assert "1.3.6.1.4.1.8072.9999.9999.2.5.0" in m.read_oids


# ------------------------------------------------------------------------------------------------
# configuration


def test_config_takes_an_snmp_source_and_refuses_bad_ones_in_one_line(tmp_path: Path) -> None:
    good = tmp_path / "good.toml"
    good.write_text(
        '[[sources]]\nname = "acu"\nkind = "snmp"\nhost = "127.0.0.1"\nport = 1161\n'
        'write_community = "private"\n[sources.oids]\nsignal = "1.3.6.1.4.1.8072.9999.9999.1.11.0"\n',
        encoding="utf-8",
    )
    cfg = load_config(str(good))
    (src,) = cfg.sources
    assert isinstance(src, SnmpSourceConfig)
    assert (src.role, src.model, src.version, src.community) == ("acu", "playpen", "2c", "public")
    for body, needle in [
        ('model = "nosuch"', "no SNMP model 'nosuch'"),
        ('role = "gps"', "an snmp source is an acu"),
        ('version = "3"', "version"),
        ('oids = { az_rel = "x" }', "is not a numeric OID"),
    ]:
        p = tmp_path / "bad.toml"
        p.write_text(
            f'[[sources]]\nname = "acu"\nkind = "snmp"\nhost = "127.0.0.1"\n{body}\n',
            encoding="utf-8",
        )
        with pytest.raises(ConfigError) as e:
            load_config(str(p))
        assert needle in str(e.value) and "\n" not in str(e.value)


# ------------------------------------------------------------------------------------------------
# against a real snmpd

pytestmark_snmpd = pytest.mark.skipif(not Path(SNMPD).exists(), reason="needs Debian's snmpd")


@pytest.fixture
def agent() -> Iterator[AcuAgent]:
    a = AcuAgent()
    a.start()
    try:
        yield a
    finally:
        a.close()


def _source(agent: AcuAgent, got: list[Received], **kw: object) -> Source:
    cfg = SnmpSourceConfig(
        name="acu",
        kind="snmp",
        host="127.0.0.1",
        port=agent.port,
        write_community="private",
        poll_hz=10,
        timeout_s=0.5,
        **kw,  # type: ignore[arg-type]
    )
    return build_source(cfg, got.append)


@pytestmark_snmpd
def test_the_source_delivers_the_agents_state_and_follows_its_changes(agent: AcuAgent) -> None:
    got: list[Received] = []

    async def main() -> None:
        src = _source(agent, got)
        src.start()
        try:
            await until(lambda: len(got) >= 2, within=30)
            r = got[-1]
            assert r.role == "acu" and r.source_name == "acu"
            assert r.raw_line.startswith("$PSATS,,T,1,KS5,113.00,123.40,213.40,90.00,43.00,2000.0*")
            assert isinstance(r.result, PSATS) and r.result.pointing_rel_deg == 123.4
            agent.set(**tracking(mode=2, lock=0, signal=300))  # lock lost: searching
            await until(
                lambda: isinstance(got[-1].result, PSATS) and not got[-1].result.locked, within=30
            )
            last = got[-1].result
            assert isinstance(last, PSATS) and last.mode == "S" and last.signal == 300.0
            h = src.health()
            assert h["kind"] == "snmp" and h["state"] == "up"
            assert h["detail"]["model"] == "playpen" and h["detail"]["replies"] >= 3
        finally:
            await src.stop()

    run(main, timeout=90)


@pytestmark_snmpd
def test_values_the_model_cannot_read_are_counted_and_dropped(agent: AcuAgent) -> None:
    got: list[Received] = []

    async def main() -> None:
        agent.set(**tracking(mode=42))
        src = _source(agent, got)
        src.start()
        try:
            await until(lambda: src.health()["rejected"].get("snmp.mode", 0) >= 2, within=30)
            assert got == []
            assert "mode: raw value '42' is not mapped" in src.health()["last_error"]
            agent.set(**tracking())
            await until(lambda: len(got) >= 1, within=30)
        finally:
            await src.stop()

    run(main, timeout=90)


@pytestmark_snmpd
def test_the_corrected_heading_is_set_on_the_acu(agent: AcuAgent) -> None:
    got: list[Received] = []

    async def main() -> None:
        src = _source(agent, got)
        src.start()
        try:
            await until(lambda: len(got) >= 1, within=30)
            assert await src.write(encode_line(hdt(201.37)))
            assert agent.sets()[-1] == (FIELD_OIDS["heading"][0], "2014")
            # the ACU reports the heading it now uses back in the next status
            assert not await src.write(b"$GPGGA,garbage\r\n")
            assert src.health()["writes_dropped"] == 1
        finally:
            await src.stop()

    run(main, timeout=90)


@pytestmark_snmpd
def test_a_silent_agent_is_recycled_and_the_source_recovers_when_it_is_back(
    agent: AcuAgent,
) -> None:
    got: list[Received] = []

    async def main() -> None:
        src = _source(agent, got, no_data_timeout_s=1.0)
        src.start()
        try:
            await until(lambda: len(got) >= 1, within=30)
            await asyncio.to_thread(agent.stop)
            await until(lambda: "no SNMP answer" in (src.health()["last_error"] or ""), within=30)
            assert src.health()["detail"]["timeouts"] >= 1
            n = len(got)
            await asyncio.to_thread(agent.start)
            await until(lambda: len(got) > n, within=30)
            assert src.health()["state"] == "up"
        finally:
            await src.stop()

    run(main, timeout=90)


@pytestmark_snmpd
def test_a_wrong_community_gets_no_data_and_says_so(agent: AcuAgent) -> None:
    got: list[Received] = []

    async def main() -> None:
        src = _source(agent, got, community="wrong")
        src.start()
        try:
            await until(lambda: src.health()["detail"]["timeouts"] >= 2, within=30)
            assert got == []
            assert "timed out" in src.health()["last_error"].lower() or "no snmp response" in (
                src.health()["last_error"].lower()
            )
        finally:
            await src.stop()

    run(main, timeout=90)


# ------------------------------------------------------------------------------------------------
# end to end: a real server whose ACU is the real snmpd


@pytestmark_snmpd
@pytest.mark.timeout(420)  # the server start and the wait below (300 s) on a busy machine
def test_a_server_with_an_snmp_acu_corrects_the_compass_and_sets_the_heading(
    agent: AcuAgent, tmp_path: Path
) -> None:
    """Compass and GPS from a recorded log (a truck parked at 37.5° N 129.1° E heading 90°,
    its compass reading 2° high), the ACU from snmpd pointing at Koreasat 5 from there: the
    server applies a −2° correction, satellite-verified, and SETs the corrected heading."""
    site = loggen.Deployment(lat=37.5, lon=129.1, heading_deg=90.0, duration_s=900.0, alt_m=0.0)
    log = loggen.generate(
        loggen.Scenario(deployments=[site], deviation=lambda h: 2.0, compass_noise_deg=0.03)
    )
    nav = tmp_path / "nav.log"
    nav.write_text(
        "# compass and GPS of tests/loggen.py's parked truck (the ACU comes from snmpd)\n"
        + "\n".join(line for line in log.lines if line.split(" ", 2)[1] != "acu")
        + "\n",
        encoding="utf-8",
    )
    az, el = loggen.look(37.5, 129.1, 0.0, 113.0)
    rel = (az - 90.0) % 360.0
    agent.set(**tracking(az_rel=round(rel * 10), az_true=None, hdg_used=None, el=round(el * 10)))
    cfg = tmp_path / "satcompass.toml"
    cfg.write_text(
        f'[[sources]]\nname = "nav"\nkind = "log"\npath = "{nav}"\n\n'
        f'[[sources]]\nname = "acu"\nkind = "snmp"\nhost = "127.0.0.1"\nport = {agent.port}\n'
        'write_community = "private"\npoll_hz = 5\ntimeout_s = 0.5\n\n'
        '[[outputs]]\nname = "to-acu"\nto_acu = "acu"\nsentences = ["HDT"]\nrate_hz = 2\n',
        encoding="utf-8",
    )
    with serve(tmp_path, scenario=None, args=("--config", str(cfg))) as srv:
        hdr = {"Authorization": f"Bearer {srv.token('read')}"}

        def heading() -> dict[str, object] | None:
            h = httpx.get(srv.base + "/api/v1/heading", headers=hdr, timeout=5).json()
            return h if h.get("mode") == "A" else None

        try:
            h = wait_until(heading, timeout_s=300)  # ~30 s on a quiet machine
        except AssertionError:
            st = httpx.get(srv.base + "/api/v1/status", headers=hdr, timeout=10).json()
            raise AssertionError(
                f"no satellite-verified heading: state {st['state']}, blocking {st['blocking']},"
                f" acu {st['acu']}, sources {st['sources']}"
            ) from None
        assert h is not None
        assert abs(float(h["correction_deg"]) + 2.0) < 0.1  # type: ignore[arg-type]
        st = httpx.get(srv.base + "/api/v1/status", headers=hdr, timeout=5).json()
        assert st["sources"]["acu"]["kind"] == "snmp" and st["sources"]["acu"]["state"] == "up"
        assert st["acu"]["mode"] == "T" and st["acu"]["sat_id"] == "KS5"
        # the corrected heading (≈ the true 90°) is what the ACU is given, in tenths
        wait_until(lambda: any(abs(int(v) - 900) <= 2 for _, v in agent.sets()), timeout_s=30)
