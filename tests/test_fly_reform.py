"""The show goes on (`--policy reform`): a vehicle that drops out lands, and the others re-form the shape
without it and fly the rest of the show. Five fake vehicles that wander as PX4 SITL does, a fault at each
phase; then twelve that lose two in different phases and still draw the shape."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from fly_support import MIN_SEPARATION, ORIGIN_POINT, completed_flight, diamond_file, fake_vehicles, formation_file, \
    last_value, min_separation_flown, run_cli, run_cli_at_phases, write_fleet

from clipswarm_gcs.formation.layout import formation_outline, largest_dark_stretch, on_outline_share
from clipswarm_gcs.formation.types import Formation
from clipswarm_gcs.frames import heading_axes
from clipswarm_gcs.sitl.fake.faults import Faults
from clipswarm_gcs.sitl.fake.fleet import FakeFleet

pytestmark = pytest.mark.flight

WANDER = {"all": {"wander": True}}


def landed_and_disarmed(rec, sysids):
    for sid in sysids:
        assert last_value(rec, "landed", sid) == "ON_GROUND", sid
        assert last_value(rec, "armed", sid) is False, sid
    assert set(sysids) <= set(rec.end["summary"]["landed"])


def test_a_vehicle_that_fails_preflight_stays_down_and_the_others_fly_the_show_re_drawn(tmp_path):
    fleet = write_fleet(tmp_path / "fleet.yaml", 5, faults={**WANDER, 2: {"refuse_arming": True}})
    missions = tmp_path / "missions"
    result = run_cli("fly", "a diamond", "--fleet", str(fleet), "--formation", str(diamond_file(tmp_path / "d.json")),
                     "--missions", str(missions), "--no-live", "--policy", "reform", "--preflight-timeout", "4")
    rec = completed_flight(result, missions)
    (dropped,) = rec.events_of("dropped")
    assert dropped["detail"]["sysids"] == [2] and dropped["detail"]["reason"].startswith("preflight")
    assert [v["sysid"] for v in rec.plan["vehicles"]] == [1, 3, 4, 5]  # the plan flown: the show re-drawn for four
    assert not any(r[1] for r in rec.telemetry["armed"][2])
    landed_and_disarmed(rec, [1, 3, 4, 5])
    assert "1 dropped out (drone-2)" in result.stderr.strip().splitlines()[-1]


def test_a_vehicle_that_does_not_take_off_is_left_down_and_the_others_re_form_in_the_air(tmp_path):
    fleet = write_fleet(tmp_path / "fleet.yaml", 5, faults={**WANDER, 4: {"ignore_takeoffs": 5}})
    missions = tmp_path / "missions"
    result = run_cli("fly", "a diamond", "--fleet", str(fleet), "--formation", str(diamond_file(tmp_path / "d.json")),
                     "--missions", str(missions), "--no-live", "--policy", "reform")
    rec = completed_flight(result, missions)
    (dropped,) = rec.events_of("dropped")
    assert dropped["detail"]["sysids"] == [4] and "takeoff_failed" in dropped["detail"]["reason"]
    (replan,) = rec.replans
    assert [v["sysid"] for v in replan["plan"]["vehicles"]] == [1, 2, 3, 5]
    assert replan["plan"]["phases"][0]["name"] != "takeoff"  # from the air
    landed_and_disarmed(rec, [1, 2, 3, 4, 5])
    assert min_separation_flown(rec) >= MIN_SEPARATION


def three_shapes(tmp_path):
    square = formation_file(tmp_path / "square.json", [(10, 10), (90, 10), (90, 90), (10, 90), (50, 10)], "a square")
    triangle = formation_file(tmp_path / "triangle.json", [(10, 10), (90, 10), (50, 90), (30, 50), (70, 50)],
                              "a triangle")
    return [diamond_file(tmp_path / "d.json"), square, triangle]


@pytest.mark.parametrize("when, shapes, reformed", [
    ("transit", 1, True), ("hold", 1, True), ("transition", 3, True), ("descend", 1, True)])
def test_a_vehicle_lost_in_flight_lands_and_the_others_finish_the_show(tmp_path, when, shapes, reformed):
    fleet = write_fleet(tmp_path / "fleet.yaml", 5, sitl=False, hold=3.0)
    formations = three_shapes(tmp_path)[:shapes]
    missions = tmp_path / "missions"
    args = ["fly", *(f.stem for f in formations), "--fleet", str(fleet), "--missions", str(missions), "--no-live",
            "--policy", "reform", *[a for f in formations for a in ("--formation", str(f))]]
    specs = [s.model_copy(update={"faults": Faults(wander=True)}) for s in fake_vehicles(fleet)]
    with FakeFleet(specs, origin=ORIGIN_POINT) as fake:
        def lose_link(_):
            three = fake.vehicle(3)
            three.set_faults(three.faults.model_copy(update={"link_lost_at": fake.now()}))

        result = run_cli_at_phases(args, missions, [(when, lose_link)])
        lost = fake.vehicle(3)
        down_on_its_own = not lost.commander.airborne and not lost.commander.armed
    rec = completed_flight(result, missions)
    (dropped,) = rec.events_of("dropped")
    assert dropped["detail"]["sysids"] == [3] and "link_lost" in dropped["detail"]["reason"]
    if reformed:
        (replan,) = rec.replans
        assert [v["sysid"] for v in replan["plan"]["vehicles"]] == [1, 2, 4, 5]
        (reformed,) = rec.events_of("reformed")
        assert reformed["detail"]["dropped"] == [3] and reformed["detail"]["vehicles"] == [1, 2, 4, 5]
    landed_and_disarmed(rec, [1, 2, 4, 5])
    assert down_on_its_own  # its own failsafe brought it down where it was
    assert min_separation_flown(rec) >= MIN_SEPARATION
    if shapes == 3:  # every formation still to come was flown by the four
        assert len(reformed["detail"]["formations"]) >= 2


def outline_formation(robots: int) -> list[tuple[float, float]]:
    """`robots` points evenly round a diamond (corners included)."""
    corners = np.array([(50, 95), (5, 50), (50, 5), (95, 50)], float)
    per = robots // 4
    return [tuple(corners[k] + (corners[(k + 1) % 4] - corners[k]) * i / per) for k in range(4) for i in range(per)]


def test_twelve_lose_two_in_different_phases_and_ten_still_draw_the_shape(tmp_path):
    fleet = write_fleet(tmp_path / "fleet.yaml", 12, sitl=False, size=20.0, hold=3.0)
    shape = formation_file(tmp_path / "diamond12.json", outline_formation(12), "a diamond")
    missions = tmp_path / "missions"
    args = ["fly", "a diamond", "--fleet", str(fleet), "--formation", str(shape), "--missions", str(missions),
            "--no-live", "--policy", "reform"]
    specs = [s.model_copy(update={"faults": Faults(wander=True)}) for s in fake_vehicles(fleet)]
    with FakeFleet(specs, origin=ORIGIN_POINT) as fake:
        def lose(sysid):
            def act(_):
                v = fake.vehicle(sysid)
                v.set_faults(v.faults.model_copy(update={"link_lost_at": fake.now()}))
            return act

        result = run_cli_at_phases(args, missions, [("transit", lose(5)), ("hold", lose(9))])
    rec = completed_flight(result, missions)
    assert sorted(s for e in rec.events_of("dropped") for s in e["detail"]["sysids"]) == [5, 9]
    assert len(rec.replans) == 2
    survivors = [s for s in range(1, 13) if s not in (5, 9)]
    landed_and_disarmed(rec, survivors)
    assert min_separation_flown(rec) >= MIN_SEPARATION
    # the shape the ten held last, against the searched outline (both in canvas units)
    last = rec.replans[-1]["plan"]["formations"][0]
    show = yaml.safe_load(fleet.read_text())["show"]
    right, _ = heading_axes(show["heading"])
    targets = np.asarray(last["targets"], float)
    centre = np.array([show["center"][0], show["center"][1], show["altitude"]])
    uv = np.column_stack([(targets - centre) @ right, targets[:, 2] - centre[2]]) / last["scale_m_per_unit"]
    original = Formation.load(shape)
    lo, hi = original.positions.min(axis=0), original.positions.max(axis=0)
    canvas = uv + (lo + hi) / 2
    outline = formation_outline(original.positions, original.contour)
    assert len(canvas) == 10
    assert on_outline_share(canvas, outline) >= 0.95
    assert largest_dark_stretch(canvas, outline) <= 1.5
    assert math.isfinite(min_separation_flown(rec))
