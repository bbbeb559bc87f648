"""Re-forming a show when vehicles drop out: the shapes re-laid for those left, the new plan, its keep-out columns."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet.stream import PlanPath
from clipswarm_gcs.fleet_file import FleetConfig
from clipswarm_gcs.formation.layout import formation_outline, largest_dark_stretch, on_outline_share, relaid
from clipswarm_gcs.formation.shapes import SHAPES, perimeter_points, place
from clipswarm_gcs.formation.types import CANVAS, Formation
from clipswarm_gcs.planning.geometry import place_formation
from clipswarm_gcs.planning.planner import column_crossings, cruise_conflicts, out_of_columns, plan_show
from clipswarm_gcs.planning.reform import reform, reform_on_ground, remaining
from clipswarm_gcs.planning.safety import check, column_ends, footprint, in_keep_out, on_footprint
from clipswarm_gcs.planning.types import Phase

from plan_cases import diamond, fleet

DROPPED = (3, 7)  # rows of the 12-vehicle plan that drop out


def shape(name: str, robots: int, contour: str = "hull") -> Formation:
    """`robots` points evenly on a vocabulary shape's outline, 70 canvas units across."""
    points = place(perimeter_points(SHAPES[name].polygon, robots, 0.1), 0.7 * CANVAS, np.full(2, CANVAS / 2))
    return Formation(positions=points, prompt=f"a {name}", score=0.5, contour=contour, scorer="test")


def show(plane: str, center=(0.0, 40.0)) -> tuple[FleetConfig, list[Formation]]:
    """12 vehicles, a diamond then a hexagon, 40 m north of the launch area."""
    return fleet(12, size=30.0, plane=plane, center=center), [diamond(12), shape("hexagon", 12)]


def in_plane(points: np.ndarray, plane: str) -> np.ndarray:
    """Show-frame points of a heading-0 shape in its own plane's coordinates."""
    return points[:, [0, 2]] if plane == "vertical" else points[:, :2]


def drop(plan, formations, config, t, rows=DROPPED, moving=False):
    """Re-form `plan` at `t` without `rows`, everyone else where the plan has them (at rest unless `moving`)."""
    pos, vel = plan.state_at(t)
    keep = [i for i in range(len(plan.sysids)) if i not in rows]
    lost = {plan.sysids[i]: pos[i] for i in rows}
    velocities = vel[keep] if moving else np.zeros((len(keep), 3))
    result = reform(plan, formations, t, [plan.sysids[i] for i in keep], pos[keep], velocities, lost, config)
    return result, pos[keep], velocities, np.array(list(lost.values()))


def mid(plan, name: str, formation: int = 0) -> float:
    phase = next(p for p in plan.phases if p.name == name and p.formation == formation)
    return (phase.t_start + phase.t_end) / 2


@pytest.mark.parametrize("name, robots, left, contour", [
    ("square", 12, 10, "hull"), ("triangle", 12, 9, "hull"), ("circle", 40, 30, "hull"), ("hexagon", 12, 10, "hull"),
    ("diamond", 40, 38, "hull"), ("star", 40, 30, "alpha"), ("heart", 40, 36, "alpha")])
def test_relaid_lights_the_shape_s_outline_evenly_for_fewer_robots(name, robots, left, contour):
    found = shape(name, robots, contour)
    spacing = 0.98 * cKDTree(found.positions).query(found.positions, k=2)[0][:, 1].min()
    fewer = relaid(found, left, spacing)
    outline = formation_outline(found.positions, contour)
    assert len(fewer.positions) == left and fewer.prompt == found.prompt and fewer.colour == found.colour
    assert on_outline_share(fewer.positions, outline) >= 0.95
    assert largest_dark_stretch(fewer.positions, outline) <= 1.5
    assert cKDTree(fewer.positions).query(fewer.positions, k=2)[0][:, 1].min() >= spacing * (1 - 1e-9)


def test_which_formations_remain_and_the_way_out_of_them():
    config, formations = show("vertical")
    plan = plan_show(config, formations)
    heading = np.array([0.0, 1.0, 0.0])
    assert remaining(plan, mid(plan, "transit"))[0] == [0, 1]
    assert np.allclose(remaining(plan, mid(plan, "transit"))[1], [0, 0, 1])
    kept, normal = remaining(plan, mid(plan, "hold"))
    assert kept == [0, 1] and np.allclose(normal, heading)
    assert remaining(plan, mid(plan, "transition", 1))[0] == [1]
    layered = replace(plan, phases=[Phase("hold", 0.0, 10.0, 0), Phase("leave", 10.0, 12.0, 1),
                                    Phase("transition", 12.0, 20.0, 1)])
    kept, normal = remaining(layered, 11.0)  # leaving the diamond for the hexagon
    assert kept == [1] and np.allclose(normal, heading)
    assert remaining(plan, mid(plan, "hold", 1))[0] == [1]
    assert remaining(plan, mid(plan, "return", None))[0] == []


def check_re_formed(result, plan, formations, config, starts, lost, plane):
    """What every re-formed show must be: for the vehicles left, from where they are, safe, home at the end.
    Returns each formation's lights and the original's outline, in the shape's plane."""
    new = result.plan
    assert result.ok, result.reason
    assert new.safety.ok
    flying = [s for i, s in enumerate(plan.sysids) if i not in DROPPED]
    assert new.sysids == flying
    assert np.allclose(new.homes, plan.homes[[i for i in range(12) if i not in DROPPED]])
    assert np.allclose(new.positions[0], starts, atol=2e-4)
    assert new.phases[0].name != "takeoff" and PlanPath(new).start == 0.0
    assert np.allclose(new.positions[-1], new.homes, atol=2e-4)
    assert check(new.positions, new.velocities, new.sample_hz, config.limits, keep_out=lost).ok
    shapes = []
    for k, placed in zip(result.formations, new.formations):
        original = in_plane(place_formation(formations[k], config.show, config.limits).targets, plane)
        targets = np.asarray(placed["targets"])
        lights = in_plane(targets, plane)
        outline = formation_outline(original, "hull")
        assert len(targets) == 10
        assert on_outline_share(lights, outline) >= 0.95
        assert not in_keep_out(targets, lost, config.limits)[0].any()
        shapes.append((lights, outline))
    return shapes


@pytest.mark.parametrize("phase", ["transit", "hold"])
def test_a_vertical_show_re_forms_whole_for_the_ten_left(phase):
    config, formations = show("vertical")
    plan = plan_show(config, formations)
    result, starts, _, lost = drop(plan, formations, config, mid(plan, phase))
    assert result.formations == [0, 1]
    for lights, outline in check_re_formed(result, plan, formations, config, starts, lost, "vertical"):
        assert largest_dark_stretch(lights, outline) <= 1.5
    moved = np.asarray(result.plan.formations[0]["targets"])[:, 1] - config.show.center[1]
    if phase == "hold":  # the lost lights' columns cut the plane: the shape moves whole, in depth, out of them
        assert np.allclose(moved, moved[0]) and moved[0] != 0 and moved[0] % config.show.layer_spacing == 0
    else:
        assert np.allclose(moved, 0.0)
    assert set(result.timings) == {"layout", "assignment", "trajectories", "safety"}


def test_a_horizontal_show_rises_whole_over_the_lost_vehicles():
    config, formations = show("horizontal")
    plan = plan_show(config, formations)
    result, starts, _, lost = drop(plan, formations, config, mid(plan, "hold"))
    for lights, outline in check_re_formed(result, plan, formations, config, starts, lost, "horizontal"):
        assert largest_dark_stretch(lights, outline) <= 1.5
    rise = np.asarray(result.plan.formations[0]["targets"])[:, 2] - config.show.altitude
    assert np.allclose(rise, rise[0]) and rise[0] > lost[:, 2].max() - config.show.altitude
    assert rise[0] % config.show.layer_spacing == 0


def test_under_the_ceiling_the_points_over_the_lost_vehicles_are_left_out():
    config, formations = show("horizontal")
    config = config.model_copy(update={"limits": config.limits.model_copy(update={"max_altitude": 31.0})})
    plan = plan_show(config, formations)
    result, starts, _, lost = drop(plan, formations, config, mid(plan, "hold"))
    for lights, outline in check_re_formed(result, plan, formations, config, starts, lost, "horizontal"):
        assert largest_dark_stretch(lights, outline) > 1.5  # a corner's two lights lost: dark there
        with_lost = np.vstack([lights, in_plane(lost, "horizontal")])
        assert largest_dark_stretch(with_lost, outline) < 2.5  # dark only around the lost lights
    assert np.allclose(np.asarray(result.plan.formations[0]["targets"])[:, 2], config.show.altitude)


def test_moving_vehicles_brake_on_their_lines_first():
    config, formations = show("horizontal")
    plan = plan_show(config, formations)
    result, starts, velocities, _ = drop(plan, formations, config, mid(plan, "transit"), moving=True)
    assert result.ok, result.reason
    assert result.plan.phases[0].name == "brake"
    assert np.abs(velocities).max() > 1.0
    assert np.allclose(result.plan.velocities[0], velocities, atol=2e-4)
    stop = result.plan.phases[0].t_end
    still, _ = result.plan.state_at(stop)
    along = still - starts  # each stopped on its own line, as far as its speed asked
    assert np.allclose(np.cross(along, velocities), 0.0, atol=1e-3)


def test_a_drop_on_the_way_home_flies_straight_home():
    config, formations = show("vertical")
    plan = plan_show(config, formations)
    result, starts, _, _ = drop(plan, formations, config, mid(plan, "return", None))
    assert result.ok, result.reason
    assert result.formations == [] and result.plan.formations == []
    names = {p.name for p in result.plan.phases}
    assert names <= {"leave", "climb", "return", "descend", "land"} and "return" in names
    assert np.allclose(result.plan.positions[0], starts, atol=2e-4)
    assert np.allclose(result.plan.positions[-1], result.plan.homes, atol=2e-4)


def test_fewer_than_min_vehicles_are_refused():
    config, formations = show("horizontal")
    plan = plan_show(config, formations)
    rows = tuple(range(10))
    result, *_ = drop(plan, formations, config, mid(plan, "hold"), rows=rows)
    assert not result.ok and result.plan is None
    assert result.reason == "2 vehicles left, fewer than show.min_vehicles 3"
    with pytest.raises(UserError, match="min_vehicles"):
        FleetConfig.from_dict({**config.to_dict(), "show": {**config.show.model_dump(mode="json"), "min_vehicles": 0}})


def test_vehicles_that_fail_before_take_off_leave_the_show_to_the_others():
    config, formations = show("vertical")
    plan = plan_show(config, formations)
    ready = [s for i, s in enumerate(plan.sysids) if i not in DROPPED]
    result = reform_on_ground(plan, formations, ready, config)
    assert result.ok, result.reason
    new = result.plan
    assert new.phases[0].name == "takeoff" and PlanPath(new).start > 0
    assert new.sysids == ready and new.active.all()
    assert np.allclose(new.positions[0], new.homes) and np.allclose(new.positions[-1], new.homes, atol=2e-4)
    assert [len(f["targets"]) for f in new.formations] == [10, 10]


def test_the_keep_out_column_refuses_a_plan_that_passes_through_it():
    config, formations = show("horizontal")
    plan = plan_show(config, formations)
    k = round(mid(plan, "transit") * plan.sample_hz)
    below = plan.positions[k, 0] - [0.0, 0.0, 3.0]  # lost 3 m under where vehicle 0 flies in its transit
    report = check(plan.positions, plan.velocities, plan.sample_hz, config.limits, keep_out=below[None])
    hits = [v for v in report.violations if v.kind == "keep_out"]
    assert hits and hits[0].vehicles == [0] and hits[0].value < 1e-3
    assert "lost vehicle's column" in hits[0].describe(plan.names)
    low = plan.positions[k, 0] - [0.0, 0.0, 2 * config.limits.checked_separation]  # its column ends below the path
    assert not [v for v in check(plan.positions, plan.velocities, plan.sample_hz, config.limits,
                                 keep_out=low[None]).violations if v.kind == "keep_out"]
    start = plan.positions[0, 0]  # a vehicle that starts in a column may leave it, not come back: lost on its
    back = [v for v in check(plan.positions, plan.velocities, plan.sample_hz, config.limits,  # home, the lost
                             keep_out=start[None]).violations if v.kind in ("keep_out", "footprint")]  # one stands
    assert len(back) == 1 and back[0].vehicles == [0] and back[0].kind == "footprint"  # there when it lands
    assert back[0].t_first >= next(p.t_start for p in plan.phases if p.name == "descend")
    assert "lost vehicle on the ground" in back[0].describe(plan.names)


def test_a_lost_vehicle_s_column_stands_until_it_must_be_down_then_its_footprint_on_the_ground():
    limits = fleet(2).limits
    lost = np.array([[0.0, 0.0, 14.0]])
    down = column_ends(lost)[0]
    assert down == pytest.approx(6.0 + 14.0 / 0.7 + 10.0)
    times = np.arange(round((down + 2.0) * 10) + 1) / 10.0  # 10 Hz
    track = np.zeros((len(times), 2, 3))
    track[:, 1] = [20.0, 0.0, 5.0]  # vehicle 1 stays 20 m away; vehicle 0 comes 1 m beside it, 5 m up, from
    track[:, 0] = np.where((times >= down - 1.0)[:, None], [1.0, 0.0, 5.0], [10.0, 0.0, 5.0])  # a second before
    track[times >= down + 1.0, 0] = [1.0, 0.0, 0.0]  # it must be down, and stands there a second after
    found = {v.kind: (v.t_first, v.t_last) for v in check(track, np.zeros_like(track), 10.0, limits,
                                                          keep_out=lost).violations}
    assert found["keep_out"] == pytest.approx((down - 1.0, down), abs=0.11)  # beside it: in its column, until down
    assert found["footprint"] == pytest.approx((down + 1.0, times[-1]), abs=0.11)  # on the ground beside it
    assert on_footprint(np.array([[footprint(limits) - 0.1, 0, 0], [footprint(limits) + 0.1, 0, 0],
                                  [0, 0, footprint(limits) + 0.1]]), lost, limits)[0][:, 0].tolist() == \
        [True, False, False]


def test_a_vehicle_moves_out_of_a_column_clear_of_the_others_or_not_at_all():
    column = np.array([[0.0, 0.0, 20.0]])
    points = np.array([[3.0, 0.0, 10.0], [9.0, 0.0, 10.0], [0.0, -30.0, 10.0]])  # 0 inside; 1 on its way out
    out = out_of_columns(points, column, 5.0, 4.0)
    assert np.allclose(out[1:], points[1:]) and out[0, 2] == 10.0
    assert np.linalg.norm(out[0, :2]) == pytest.approx(5.0) and np.linalg.norm(out[0] - points[1]) >= 4.0
    assert not len(cruise_conflicts(points, out, 4.0))
    assert np.allclose(out_of_columns(points[[0, 2]], column, 5.0, 4.0)[0], [5.0, 0.0, 10.0])  # straight out
    around = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    ringed = np.vstack([[1.0, 0.0, 10.0], np.column_stack([7 * np.cos(around), 7 * np.sin(around), np.full(12, 10.0)])])
    assert out_of_columns(ringed, column, 5.0, 4.0) is None  # neighbours all round: no way out


def test_column_crossings_are_exact():
    column = np.array([[0.0, 0.0, 10.0]])
    starts = np.array([[-10, 0, 5], [-10, 0, 16], [-10, 4.9, 5], [-10, 5.1, 5], [1, 0, 5], [1, 0, 5]], float)
    goals = np.array([[10, 0, 5], [10, 0, 16], [10, 4.9, 5], [10, 5.1, 5], [10, 0, 5], [-10, 0, 5]], float)
    assert column_crossings(starts, goals, column, 5.0).tolist() == [True, False, True, False, False, True]


def lost_at(plan, formations, config, t, row, where):
    """Re-form `plan` at `t` without `row`, lost over `where` (east, north) at its altitude; the others held still."""
    pos, vel = plan.state_at(t)
    keep = [i for i in range(len(plan.sysids)) if i != row]
    lost = {plan.sysids[row]: np.r_[where, pos[row, 2]]}
    return reform(plan, formations, t, [plan.sysids[i] for i in keep], pos[keep], 0 * vel[keep], lost, config)


def test_a_vehicle_whose_home_a_lost_one_stands_on_lands_at_the_lost_one_s_home():
    config, formations = show("horizontal", center=(0.0, 0.0))
    plan = plan_show(config, formations)
    result = lost_at(plan, formations, config, mid(plan, "hold"), 5, plan.homes[6, :2] + [0.5, 0.0])
    assert result.ok, result.reason
    new = result.plan
    landed = new.positions[-1]
    moved = np.flatnonzero(np.linalg.norm(landed - new.homes, axis=1) > 1e-3)
    assert new.sysids[moved[0]] == plan.sysids[6] and len(moved) == 1
    assert np.allclose(landed[moved[0]], plan.homes[5], atol=2e-4)
    assert np.allclose(new.homes, plan.homes[[i for i in range(12) if i != 5]])  # its origin is still its home


def test_a_plan_that_cannot_keep_out_of_a_column_says_why():
    """Lost over the launch area between two homes, its own and a neighbour's: the neighbour has no free home
    to land at, and the lost vehicle will stand too near its own: no plan may fly."""
    config, formations = show("horizontal", center=(0.0, 0.0))
    plan = plan_show(config, formations)
    result = lost_at(plan, formations, config, mid(plan, "hold"), 5, (plan.homes[5, :2] + plan.homes[6, :2]) / 2)
    assert not result.ok and result.plan is not None
    assert result.reason.startswith("the re-formed plan fails its safety check: drone-7: ")
    assert "lost vehicle on the ground" in result.reason and "\n" not in result.reason


def test_a_re_formed_show_re_forms_again():
    """A second loss re-forms the re-formed plan: its formations are the given ones that `Reform.formations` names."""
    config, formations = show("horizontal")
    plan = plan_show(config, formations)
    first, _, _, lost = drop(plan, formations, config, mid(plan, "transit"))
    again = first.plan
    t = mid(again, "hold", 1)
    pos, vel = again.state_at(t)
    lost_too = {**dict(zip([plan.sysids[i] for i in DROPPED], lost)), again.sysids[0]: pos[0]}
    second = reform(again, [formations[k] for k in first.formations], t, again.sysids[1:], pos[1:], vel[1:],
                    lost_too, config)
    assert second.ok, second.reason
    assert [first.formations[k] for k in second.formations] == [1]
    assert len(second.plan.sysids) == 9 and [len(f["targets"]) for f in second.plan.formations] == [9]
    assert np.allclose(second.plan.positions[0], pos[1:], atol=2e-4)
