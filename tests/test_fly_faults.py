"""Faults in flight: the fleet policy runs, nobody else is put at risk, the record says what happened.

Each test flies five fake vehicles through the real CLI with a hand-made diamond (no
search), the fault set in the fleet file's `sitl.faults`, or, for a fault that must strike
at a point of the flight, by the test on a fake fleet of its own when the record reaches
that phase (never at a time: how far a flight is after so many seconds depends on the
machine's load).
"""

from __future__ import annotations

import signal

import numpy as np
import pytest
import yaml
from fly_support import FAST_PX4, ORIGIN_POINT, diamond_file, ever, fake_vehicles, last_value, \
    min_separation_flown, only_record, run_cli, run_cli_at_phase, write_fleet

from clipswarm_gcs.formation.types import Formation
from clipswarm_gcs.mission.analysis import closest_flown, tracking_errors
from clipswarm_gcs.sitl.fake.fleet import FakeFleet, VehicleSpec

pytestmark = pytest.mark.flight

SYSIDS = [1, 2, 3, 4, 5]


@pytest.fixture
def formation(tmp_path):
    return diamond_file(tmp_path / "diamond.json")


def fly(tmp_path, formation, faults, *extra):
    fleet = write_fleet(tmp_path / "fleet.yaml", 5, faults=faults)
    missions = tmp_path / "missions"
    result = run_cli("fly", "a diamond", "--fleet", str(fleet), "--formation", str(formation),
                     "--missions", str(missions), "--no-live", "--policy", "stop", *extra)
    return result, only_record(missions)


def policy_events(rec):
    return rec.events_of("policy")


def assert_others_down_safely(rec, others):
    for sid in others:
        assert last_value(rec, "landed", sid) == "ON_GROUND", sid
        assert last_value(rec, "armed", sid) is False, sid
    assert set(others) <= set(rec.end["summary"]["landed"])
    assert min_separation_flown(rec) > 1.5


def test_link_lost_mid_flight(tmp_path, formation):
    """drone-3's link goes silent as the transit begins, all five in the air."""
    fleet = write_fleet(tmp_path / "fleet.yaml", 5, sitl=False)
    missions = tmp_path / "missions"
    args = ["fly", "a diamond", "--fleet", str(fleet), "--formation", str(formation), "--missions", str(missions),
            "--no-live", "--policy", "stop"]
    with FakeFleet(fake_vehicles(fleet), origin=ORIGIN_POINT) as fake:
        def lose_link(_):
            three = fake.vehicle(3)
            three.set_faults(three.faults.model_copy(update={"link_lost_at": fake.now()}))

        result = run_cli_at_phase(args, missions, "transit", lose_link)
    assert result.returncode == 3, result.stderr[-3000:]
    rec = only_record(missions)
    assert rec.end["outcome"] == "aborted"
    lost = rec.events_of("link_lost")
    assert [e["sysid"] for e in lost] == [3]
    (policy,) = policy_events(rec)
    assert policy["detail"]["reason"].startswith("link_lost (vehicle 3)")
    others = [str(s) for s in SYSIDS if s != 3]
    # nothing can reach vehicle 3 (PX4's failsafe is in charge); the others, all in the air, hold, then land
    assert policy["detail"]["now"] == {"3": "none", **{s: "hold" for s in others}}
    assert policy["detail"]["then"] == {s: "land" for s in others}
    assert rec.end["summary"]["unaccounted"] == [3]
    assert_others_down_safely(rec, [1, 2, 4, 5])
    assert "drone-3" in result.stderr and "NOT landed" in result.stderr
    # after the loss, nothing more was sent to it
    t_lost = lost[0]["t"]
    assert not any(e["sysid"] == 3 and e["t"] > t_lost for e in rec.events_of("command"))


def test_vehicle_refusing_to_arm_stops_before_anything_arms(tmp_path, formation):
    result, rec = fly(tmp_path, formation, {2: {"refuse_arming": True}}, "--preflight-timeout", "4")
    assert result.returncode == 2, result.stderr[-3000:]
    assert "preflight failed" in result.stderr and "drone-2" in result.stderr
    assert "nothing was armed" in result.stderr
    checks = {e["sysid"]: e["detail"] for e in rec.events_of("preflight")}
    assert not checks[2]["ok"] and "not armable" in checks[2]["problems"][0]
    assert all(checks[s]["ok"] for s in SYSIDS if s != 2)
    (policy,) = policy_events(rec)
    assert policy["detail"]["reason"].startswith("preflight_failed (vehicle 2)")
    assert rec.end["outcome"] == "refused"
    for sid in SYSIDS:
        assert not ever(rec, "armed", sid, True)
    assert not rec.events_of("command")


def test_offboard_refused(tmp_path, formation):
    result, rec = fly(tmp_path, formation, {4: {"refuse_offboard": True}})
    assert result.returncode == 3, result.stderr[-3000:]
    (policy,) = policy_events(rec)
    assert policy["detail"]["reason"].startswith("offboard_refused (vehicle 4)")
    assert policy["detail"]["now"]["4"] == "land"
    assert {policy["detail"]["now"][str(s)] for s in SYSIDS if s != 4} == {"hold"}
    assert {policy["detail"]["then"][str(s)] for s in SYSIDS if s != 4} == {"land"}
    assert any("offboard" in e["detail"]["text"].lower() for e in rec.events_of("statustext") if e["sysid"] == 4)
    assert not ever(rec, "mode", 4, "OFFBOARD")
    assert_others_down_safely(rec, SYSIDS)
    assert rec.end["summary"]["unaccounted"] == []


def test_a_vehicle_that_took_the_take_off_and_stayed_down_gets_it_once_more_and_the_show_flies(tmp_path, formation):
    result, rec = fly(tmp_path, formation, {2: {"ignore_takeoffs": 1}})
    assert result.returncode == 0, result.stderr[-3000:]
    assert rec.end["outcome"] == "completed" and not policy_events(rec)
    (again,) = rec.events_of("takeoff_again")
    assert again["sysid"] == 2 and again["detail"]["doing"].startswith("mode ")
    assert "did not climb: take-off again" in result.stdout + result.stderr
    assert_others_down_safely(rec, SYSIDS)


def test_twenty_percent_packet_loss_still_flies_the_show(tmp_path, formation):
    result, rec = fly(tmp_path, formation, {"all": {"packet_loss_pct": 20.0}})
    assert result.returncode == 0, result.stderr[-3000:]
    assert rec.end["outcome"] == "completed" and not policy_events(rec)
    errors = tracking_errors(rec)
    assert sorted(e.sysid for e in errors) == SYSIDS
    for e in errors:
        assert e.hold_end_m < 0.5, e
    assert_others_down_safely(rec, SYSIDS)


def test_ctrl_c_mid_flight_holds_then_lands_everyone(tmp_path, formation):
    fleet = write_fleet(tmp_path / "fleet.yaml", 5, hold=6.0)
    missions = tmp_path / "missions"
    args = ["fly", "a diamond", "--fleet", str(fleet), "--formation", str(formation), "--missions", str(missions),
            "--no-live", "--policy", "stop"]
    result = run_cli_at_phase(args, missions, "hold", lambda proc: proc.send_signal(signal.SIGINT))
    assert result.returncode == 130, result.stderr[-3000:]
    rec = only_record(missions)
    assert rec.end["outcome"] == "interrupted"
    (policy,) = policy_events(rec)
    assert policy["detail"]["reason"] == f"interrupt (fleet): {signal.SIGINT.name}"
    assert {policy["detail"]["now"][str(s)] for s in SYSIDS} == {"hold"}
    assert rec.events_of("homeward")
    assert_others_down_safely(rec, SYSIDS)


def test_a_system_not_in_the_fleet_file_is_never_commanded(tmp_path, formation):
    """One port, four autopilots; the fleet file lists three. The fourth only ever gets MAVSDK's own
    discovery requests: no setpoint, no arming, no mode change."""
    fleet = write_fleet(tmp_path / "fleet.yaml", 3, sitl=False)
    data = yaml.safe_load(fleet.read_text())
    port = int(data["vehicles"][0]["url"].rsplit(":", 1)[1])
    for v in data["vehicles"]:
        v["url"] = f"udpin://127.0.0.1:{port}"  # PX4's layout past 10 instances: one port, many sysids
    fleet.write_text(yaml.safe_dump(data, sort_keys=False))
    homes = [(v["sysid"], v["home"]["north"], v["home"]["east"]) for v in data["vehicles"]] + [(7, -10.0, -10.0)]
    specs = [VehicleSpec(sysid=s, gcs_port=port, home_offset_m=(n, e), params=FAST_PX4) for s, n, e in homes]
    missions = tmp_path / "missions"
    with FakeFleet(specs, origin=ORIGIN_POINT) as fake:
        result = run_cli("fly", "a diamond", "--fleet", str(fleet), "--formation",
                         str(diamond_file(tmp_path / "d3.json", 3)), "--missions", str(missions), "--no-live", "--policy", "stop")
        stranger = fake.vehicle(7)
        listed = [fake.vehicle(s) for s in (1, 2, 3)]
        assert stranger.counters.setpoints == 0 and not stranger.commander.armed
        assert all(v.counters.setpoints > 100 for v in listed)
    assert result.returncode == 0, result.stderr[-3000:]
    rec = only_record(missions)
    assert [e["sysid"] for e in rec.events_of("ignored_system")] == [7]
    assert 7 not in rec.setpoints and not any(e["sysid"] == 7 for e in rec.events_of("command"))
    assert rec.end["outcome"] == "completed"


def test_vehicle_off_its_trajectory_lands_the_others_hold_then_land(tmp_path, formation):
    """drone-3 is capped at 0.6 m/s sideways (MPC_XY_VEL_MAX), so it falls behind in the transit."""
    fleet = write_fleet(tmp_path / "fleet.yaml", 5, sitl=False)
    specs = fake_vehicles(fleet, {3: {"MPC_XY_VEL_MAX": 0.6}})
    missions = tmp_path / "missions"
    with FakeFleet(specs, origin=ORIGIN_POINT):
        result = run_cli("fly", "a diamond", "--fleet", str(fleet), "--formation", str(formation),
                         "--missions", str(missions), "--no-live", "--policy", "stop", "--max-deviation", "1.5")
    assert result.returncode == 3, result.stderr[-3000:]
    rec = only_record(missions)
    (fault,) = [e for e in rec.events_of("fault")]
    assert fault["sysid"] == 3 and fault["detail"]["fault"] == "off_track"
    (policy,) = policy_events(rec)
    assert policy["detail"]["now"]["3"] == "land"
    assert {policy["detail"]["now"][str(s)] for s in SYSIDS if s != 3} == {"hold"}
    assert rec.events_of("homeward")
    assert_others_down_safely(rec, SYSIDS)
    assert rec.end["summary"]["unaccounted"] == []


def test_two_vehicles_too_close_both_hold_then_everyone_lands(tmp_path):
    """Three vehicles in a row 5 m apart; drone-1 flies every offboard setpoint 3.5 m east, towards
    drone-2 (within --max-deviation, 5 m here, so only the pair monitor can catch it)."""
    row = Formation(positions=np.array([(10, 50), (50, 50), (90, 50)], float), prompt="a row", score=1.0)
    fleet = write_fleet(tmp_path / "fleet.yaml", 3, faults={1: {"setpoint_offset_m": [0.0, 3.5, 0.0]}})
    missions = tmp_path / "missions"
    result = run_cli("fly", "a row", "--fleet", str(fleet), "--formation", str(row.save(tmp_path / "row.json")),
                     "--missions", str(missions), "--no-live", "--policy", "stop", "--max-deviation", "5")
    assert result.returncode == 3, result.stderr[-3000:]
    rec = only_record(missions)
    faults = rec.events_of("fault")  # the first starts the policy; the upper one may come down beside the lower
    assert faults and all(f["detail"]["fault"] == "too_close" and {f["sysid"], f["detail"]["peer"]} == {1, 2}
                          for f in faults)
    (policy,) = policy_events(rec)
    assert policy["detail"]["reason"].startswith("too_close (vehicles")
    assert policy["detail"]["now"] == {"1": "hold", "2": "hold", "3": "hold"}
    assert policy["detail"]["then"] == {"1": "land", "2": "land", "3": "land"}
    held = {e["sysid"] for e in rec.events_of("command") if e["detail"]["command"] == "hold"}
    assert held == {1, 2}  # the pair in PX4 Hold; drone-3 held on its setpoint and went home along the plan
    flown = closest_flown(rec)
    assert set(flown.sysids) == {1, 2} and flown.distance_m < 2.0  # they really came that close
    for sid in (1, 2, 3):
        assert last_value(rec, "landed", sid) == "ON_GROUND" and last_value(rec, "armed", sid) is False
    assert rec.end["summary"]["landed"] == [1, 2, 3] and rec.end["summary"]["unaccounted"] == []
