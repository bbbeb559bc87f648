"""Known failsafes: each vehicle lands where it is when the ground station loses it, and gets its own
settings back after the flight if it can be reached."""

from __future__ import annotations

import math
import time

import pytest
import yaml
from fly_support import FAST_PX4, ORIGIN, diamond_file, only_record, run_cli_at_phase, write_fleet

from clipswarm_gcs.frames import GeoPoint
from clipswarm_gcs.px4 import DataLinkLossAction, OffboardLossAction
from clipswarm_gcs.sitl.fake.fleet import FakeFleet, VehicleSpec

pytestmark = pytest.mark.flight

ORIGIN_POINT = GeoPoint(ORIGIN["lat"], ORIGIN["lon"], ORIGIN["alt"])
OWN = {1: {"NAV_DLL_ACT": DataLinkLossAction.RETURN}, 2: {}, 3: {"COM_OBL_RC_ACT": OffboardLossAction.HOLD}}
"""Each vehicle's own failsafes before the flight (the rest PX4's defaults, 0 and 0)."""
SHOW = {"NAV_DLL_ACT": DataLinkLossAction.LAND, "COM_OBL_RC_ACT": OffboardLossAction.LAND}


def failsafes(fake: FakeFleet, sysid: int) -> dict[str, int]:
    return {name: fake.vehicle(sysid).params.int(name) for name in SHOW}


def test_a_lost_vehicle_lands_where_it_is_and_the_others_get_their_own_failsafes_back(tmp_path):
    fleet = write_fleet(tmp_path / "fleet.yaml", 3, sitl=False)
    vehicles = yaml.safe_load(fleet.read_text())["vehicles"]
    specs = [VehicleSpec(sysid=v["sysid"], gcs_port=int(v["url"].rsplit(":", 1)[1]),
                         home_offset_m=(v["home"]["north"], v["home"]["east"]),
                         params={**FAST_PX4, "COM_FAIL_ACT_T": 1.0, **OWN[v["sysid"]]}) for v in vehicles]
    missions = tmp_path / "missions"
    args = ["fly", "a diamond", "--fleet", str(fleet), "--formation", str(diamond_file(tmp_path / "d3.json", 3)),
            "--missions", str(missions), "--no-live", "--policy", "stop"]
    with FakeFleet(specs, origin=ORIGIN_POINT) as fake:
        three = fake.vehicle(3)
        lost_at: list[tuple[float, ...]] = []

        def lose_link(_):
            assert failsafes(fake, 3) == SHOW  # set before anything armed
            lost_at.append(tuple(three.commander.body.pos))
            three.set_faults(three.faults.model_copy(update={"link_lost_at": fake.now()}))

        result = run_cli_at_phase(args, missions, "hold", lose_link)
        deadline = time.monotonic() + 120.0  # a guard against hanging, not a bar
        while three.commander.armed and time.monotonic() < deadline:
            time.sleep(0.2)
        down = tuple(three.commander.body.pos)
        assert not three.commander.armed and three.commander.body.on_ground
        own = {sid: failsafes(fake, sid) for sid in (1, 2, 3)}
    assert result.returncode == 3, result.stderr[-3000:]
    (where,) = lost_at
    assert math.hypot(down[0] - where[0], down[1] - where[1]) < 1.0  # straight down from where it was lost
    assert math.hypot(down[0], down[1]) > 3.0  # not back to its home (its NED origin)
    assert own[1] == {**{n: 0 for n in SHOW}, **OWN[1]} and own[2] == {n: 0 for n in SHOW}
    assert own[3] == SHOW  # out of reach: it keeps the show's
    rec = only_record(missions)
    told = {e["sysid"]: e["detail"] for e in rec.events_of("failsafes")}
    assert told[1] == {"old": {"NAV_DLL_ACT": 2, "COM_OBL_RC_ACT": 0}, "new": SHOW}
    assert told[3]["old"] == {"NAV_DLL_ACT": 0, "COM_OBL_RC_ACT": 5} and told[3]["new"] == SHOW
    restored = {e["sysid"]: e["detail"]["values"] for e in rec.events_of("failsafes_restored")}
    assert restored == {1: {"NAV_DLL_ACT": 2, "COM_OBL_RC_ACT": 0}, 2: {"NAV_DLL_ACT": 0, "COM_OBL_RC_ACT": 0}}
    (kept,) = rec.events_of("failsafes_kept")
    assert kept["sysid"] == 3 and kept["detail"]["reason"] == "out of reach"
    assert "drone-3 keeps the show's failsafes NAV_DLL_ACT=3, COM_OBL_RC_ACT=4 (out of reach)" in result.stdout + result.stderr
