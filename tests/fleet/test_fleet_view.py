"""`satcompass fleet` against a real mosquitto and two real vehicle servers: one row per
vehicle with its heading, mode, reason and uncertainty, offline since T when it goes away,
its history kept once per event, behind the console's sign-in, and read only."""

from __future__ import annotations

import signal
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.broker import MOSQUITTO, PASSWORD, USER, Broker, running_broker, vehicle_env
from tests.serving import ADMIN_PASSWORD, Server, serve, wait_until

pytestmark = pytest.mark.skipif(not Path(MOSQUITTO).exists(), reason="needs Debian's mosquitto")


def env(broker: Broker, vehicle: str) -> dict[str, str]:
    # a killed vehicle's Last Will within ~8 s
    return vehicle_env(broker, vehicle, keepalive_s="5", offline_after_s="8")


@pytest.fixture
def broker() -> Iterator[Broker]:
    yield from running_broker()


def signed_in(fleet: Server) -> httpx.Client:
    c = httpx.Client(base_url=fleet.base, timeout=10, follow_redirects=False)
    r = c.post("/login", data={"name": "admin", "password": ADMIN_PASSWORD, "next": "/"})
    assert r.status_code == 303, r.text
    return c


def vehicles(c: httpx.Client) -> dict[str, dict[str, object]]:
    r = c.get("/api/v1/fleet")
    assert r.status_code == 200, r.text
    return {v["vehicle"]: v for v in r.json()["vehicles"]}


def test_the_fleet_page_shows_every_vehicle_and_who_went_offline_when(
    broker: Broker, tmp_path: Path
) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    (tmp_path / "f").mkdir()
    cfg = tmp_path / "fleet.toml"
    cfg.write_text(f'[mqtt]\nurl = "{broker.url}"\nusername = "{USER}"\npassword = "{PASSWORD}"\n'
                   'offline_after_s = 8\n', encoding="utf-8")  # fmt: skip
    with serve(tmp_path / "f", scenario=None, command="fleet", args=("--config", str(cfg)),
               db=tmp_path / "f" / "fleet.db") as fleet:  # fmt: skip
        anon = httpx.get(fleet.base + "/", timeout=10)
        assert anon.status_code == 303 and anon.headers["location"].startswith("/login")
        assert httpx.get(fleet.base + "/api/v1/fleet", timeout=10).status_code == 401
        c = signed_in(fleet)
        with (
            serve(tmp_path / "a", env=env(broker, "truck-1")) as t1,
            serve(tmp_path / "b", env=env(broker, "truck-2")) as t2,
        ):
            both = wait_until(
                lambda: (
                    (v := vehicles(c)).keys() >= {"truck-1", "truck-2"}
                    and all(x["online"] and x["heading_deg"] is not None for x in v.values())
                    and v
                ),
                60,
            )
            assert {"mode", "reason", "uncertainty_deg", "heading_age_s", "last_verified",
                    "alarms"} <= both["truck-1"].keys()  # fmt: skip
            # the simulator's first correction reaches the fleet as verified, with its time
            v = wait_until(lambda: (x := vehicles(c))["truck-1"]["last_verified"] and x, 120)
            assert v["truck-1"]["mode"] in ("A", "E")
            page = c.get("/")
            assert page.status_code == 200 and 'id="vehicle-truck-1"' in page.text
            assert 'id="vehicle-truck-2"' in page.text and "palette-" in page.text
            # history: the vehicle's corrections, once each
            ev = c.get("/api/v1/fleet/truck-1/events", params={"kind": "corrections"}).json()
            seqs = [e["seq"] for e in ev["items"]]
            assert seqs and len(seqs) == len(set(seqs))
            assert c.get("/fleet/truck-1").status_code == 200
            assert c.get("/api/v1/fleet/truck-1/events", params={"kind": "x"}).status_code == 422
            # a clean stop: "offline" at once; a kill: the broker's Last Will
            t2.proc.send_signal(signal.SIGINT)
            t2.proc.wait(30)
            off = wait_until(lambda: not (x := vehicles(c))["truck-2"]["online"] and x, 30)
            assert off["truck-2"]["offline_since"] and off["truck-2"]["mode"] == "V"
            assert "offline since" in c.get("/fleet/rows").text
            t1.proc.send_signal(signal.SIGKILL)
            t1.proc.wait(30)
            wait_until(lambda: not vehicles(c)["truck-1"]["online"], 60)
        # read only: nothing to post but the sign-out
        assert c.post("/", data={}).status_code == 405
        assert c.put("/api/v1/fleet", json={}).status_code == 405
