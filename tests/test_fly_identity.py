"""One vehicle per sysid: a second autopilot answering as a listed vehicle's sysid stops the flight
before anything arms.

Every PX4 ships with MAV_SYS_ID 1: a stranger left running on the fleet's port (here a second
fake fleet, as `clipswarm-gcs sitl fake` beside the fleet's own) is merged into one System by
MAVSDK. Without the check, the fleet flies and the stranger flies vehicle 1's setpoints 10 m off.
"""

from __future__ import annotations

import pytest
import yaml
from fly_support import FAST_PX4, ORIGIN, diamond_file, only_record, run_cli, write_fleet

from clipswarm_gcs.frames import GeoPoint
from clipswarm_gcs.sitl.fake.fleet import FakeFleet, VehicleSpec

pytestmark = pytest.mark.flight

ORIGIN_POINT = GeoPoint(ORIGIN["lat"], ORIGIN["lon"], ORIGIN["alt"])


def test_two_autopilots_with_one_sysid_on_one_port_fail_preflight_and_nothing_arms(tmp_path):
    fleet = write_fleet(tmp_path / "fleet.yaml", 2, sitl=False)
    vehicles = yaml.safe_load(fleet.read_text())["vehicles"]
    specs = [VehicleSpec(sysid=v["sysid"], gcs_port=int(v["url"].rsplit(":", 1)[1]),
                         home_offset_m=(v["home"]["north"], v["home"]["east"]), params=FAST_PX4) for v in vehicles]
    north, east = specs[0].home_offset_m
    stranger = VehicleSpec(sysid=1, gcs_port=specs[0].gcs_port, home_offset_m=(north, east + 10.0), params=FAST_PX4)
    missions = tmp_path / "missions"
    with FakeFleet(specs, origin=ORIGIN_POINT) as fake, FakeFleet([stranger], origin=ORIGIN_POINT) as beside:
        result = run_cli("fly", "a diamond", "--fleet", str(fleet), "--formation",
                         str(diamond_file(tmp_path / "d2.json", 2)), "--missions", str(missions), "--no-live",
                         "--preflight-timeout", "5")
        autopilots = [fake.vehicle(1), fake.vehicle(2), beside.vehicle(1)]
        assert not any(a.commander.armed or a.commander.ever_airborne for a in autopilots)
        assert all(a.counters.setpoints == 0 for a in autopilots)
    assert result.returncode == 2, result.stderr[-3000:]
    assert "preflight failed for 1 of 2 vehicles" in result.stderr
    assert "drone-1: two autopilots answer as sysid 1" in result.stderr and "10.0 m apart" in result.stderr
    rec = only_record(missions)
    checks = {e["sysid"]: e["detail"]["problems"] for e in rec.events_of("preflight")}
    assert checks[2] == [] and any(p.startswith("two autopilots answer as sysid 1") for p in checks[1])
    assert not any(e["detail"]["command"] in ("arm", "takeoff") for e in rec.events_of("command"))
