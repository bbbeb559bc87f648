"""Safety: a plan built to collide is repaired or refused, never exported; every limit is caught."""

import numpy as np
import pytest
from rich.console import Console

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet_file import FleetConfig, Limits
from clipswarm_gcs.formation.types import Formation
from clipswarm_gcs.planning.export import safety_table, write_outputs
from clipswarm_gcs.planning.geometry import UP
from clipswarm_gcs.planning.planner import PlanOptions, Timeline, cruise_conflicts, layered_move, plan_show
from clipswarm_gcs.planning.safety import check
from clipswarm_gcs.planning.trajectory import line_moves
from clipswarm_gcs.planning.types import Plan

LIMITS = Limits()
DT = 0.1


def swap_plan(repair: bool) -> Plan:
    """Two vehicles take off to 10 m, swap places at that altitude, and land."""
    config = FleetConfig.from_dict({"vehicles": [
        {"url": "udpin://127.0.0.1:14540", "sysid": 1, "home": {"east": 0, "north": 0}},
        {"url": "udpin://127.0.0.1:14541", "sysid": 2, "home": {"east": 6, "north": 0}}]})
    homes = config.homes()
    up = homes + [0, 0, 10]
    timeline = Timeline(homes, DT)
    timeline.add("takeoff", line_moves(homes, up, LIMITS, DT))
    move = layered_move(up, up[::-1], LIMITS, dt=DT, layer_spacing=LIMITS.checked_separation + 1, start_normal=UP,
                        goal_normal=UP, repair=repair)
    timeline.add_move(("leave", "transition", "approach"), move, 0)
    timeline.add("land", line_moves(up[::-1], homes[::-1], LIMITS, DT))
    pos, vel, phases = timeline.sample()
    plan = Plan(vehicles=[{"index": i, "name": v.name, "sysid": v.sysid, "url": v.url, "home": homes[i].tolist(),
                           "active": True} for i, v in enumerate(config.vehicles)],
                formations=[], assignment=[[1, 0]], phases=phases, sample_hz=1 / DT, positions=pos, velocities=vel,
                limits=LIMITS.model_dump(mode="json"), show={}, options={"repair": repair})
    plan.safety = check(plan.positions, plan.velocities, plan.sample_hz, LIMITS)
    return plan


def test_swap_at_one_altitude_is_repaired_with_a_layer(tmp_path):
    plan = swap_plan(repair=True)
    assert plan.safety.ok, [v.describe(plan.names) for v in plan.safety.violations]
    assert plan.safety.min_distance >= LIMITS.checked_separation
    assert [p.name for p in plan.phases] == ["takeoff", "leave", "transition", "approach", "land"]
    assert all(p.layers == 2 for p in plan.phases[1:4])
    write_outputs(plan, tmp_path / "out")
    assert (tmp_path / "out" / "plan.json").exists()


def test_swap_without_repair_is_refused_and_nothing_is_written(tmp_path):
    plan = swap_plan(repair=False)
    assert not plan.safety.ok
    sep = [v for v in plan.safety.violations if v.kind == "separation"]
    assert len(sep) == 1 and sep[0].vehicles == [0, 1]
    cruise = next(p for p in plan.phases if p.name == "transition")
    assert sep[0].t == pytest.approx((cruise.t_start + cruise.t_end) / 2, abs=0.11)  # head-on at half way
    assert sep[0].value < 0.5
    assert "drone-1 & drone-2" in sep[0].describe(plan.names)
    with pytest.raises(UserError, match="plan refused"):
        write_outputs(plan, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_exact_cruise_conflicts_match_dense_sampling():
    rng = np.random.default_rng(3)
    starts, goals = rng.uniform(-20, 20, (40, 3)), rng.uniform(-20, 20, (40, 3))
    beta = np.linspace(0, 1, 4001)[:, None, None]
    pos = starts + beta * (goals - starts)
    d = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1).min(axis=0)
    i, j = np.triu_indices(40, 1)
    sampled = {(a, b) for a, b, bad in zip(i, j, d[i, j] < 3.0) if bad}
    exact = {tuple(p) for p in cruise_conflicts(starts, goals, 3.0).tolist()}
    assert exact >= sampled and len(exact - sampled) <= 1  # sampling can only miss the closest instant


def synthetic(n_t=50, n=3):
    """Three vehicles at rest, 10 m apart at 20 m altitude."""
    pos = np.zeros((n_t, n, 3))
    pos[:, :, 0] = np.arange(n) * 10.0
    pos[:, :, 2] = 20.0
    return pos, np.zeros_like(pos)


def test_a_clean_plan_passes():
    pos, vel = synthetic()
    report = check(pos, vel, 10.0, LIMITS)
    assert report.ok and report.min_distance == pytest.approx(10.0)
    np.testing.assert_allclose(report.closest, 10.0)


def test_separation_is_checked_with_a_tracking_allowance_each_side():
    pos, vel = synthetic()
    pos[:, 1, 0] = 4.0  # vehicles 0 and 1 stand 4 m apart: over min_separation 3 m, under 3 + 2 x 1 m
    report = check(pos, vel, 10.0, LIMITS)
    (v,) = report.violations
    assert v.kind == "separation" and v.vehicles == [0, 1] and v.limit == report.checked_separation == 5.0
    console = Console(width=200, record=True)
    console.print(safety_table(report, ["a", "b", "c"]))
    assert "5 m (3 + 2 x 1 tracking)" in console.export_text()
    assert check(pos, vel, 10.0, Limits(tracking_allowance=0.0)).ok


@pytest.mark.parametrize("kind", ["speed_xy", "speed_up", "speed_down", "acceleration", "floor", "ceiling",
                                  "geofence", "separation"])
def test_each_limit_is_caught_with_vehicle_time_and_value(kind):
    pos, vel = synthetic()
    limits = LIMITS
    t = np.arange(len(pos)) / 10.0
    if kind == "speed_xy":
        pos[20:, 1, 1] = (t[20:] - t[20]) * 12.0  # vehicle 1 flies north at 12 m/s from t = 2 s
    elif kind == "speed_up":
        pos[20:, 1, 2] += (t[20:] - t[20]) * 3.0
    elif kind == "speed_down":
        pos[20:, 1, 2] -= (t[20:] - t[20]) * 2.5
    elif kind == "acceleration":
        vel[20:, 1, 0] = 1.0  # a 1 m/s step in 0.1 s: 10 m/s^2
        pos[20:, 1, 0] += (t[20:] - t[20]) * 1.0
    elif kind == "floor":
        pos[:, 1, 2] = 1.0
        pos[20:, 1, 0] += (t[20:] - t[20]) * 1.0  # sideways at 1 m altitude
    elif kind == "ceiling":
        pos[20:30, 1, 2] = 151.0
    elif kind == "geofence":
        limits = Limits(geofence=[(-5, -5), (25, -5), (25, 5), (-5, 5)])
        pos[20:, 1, 1] = np.minimum((t[20:] - t[20]) * 4.0, 8.0)  # leaves north through the fence at 5 m
    elif kind == "separation":
        pos[20:, 1, 0] = np.maximum(10.0 - (t[20:] - t[20]) * 4.0, 2.0)  # closes to 2 m from vehicle 0
    report = check(pos, vel, 10.0, limits)
    found = [v for v in report.violations if v.kind == kind]
    assert len(found) == 1, report.violations
    v = found[0]
    assert 1 in v.vehicles
    assert v.t_first >= 1.9 or kind in ("floor",)
    expected = {"speed_xy": 12.0, "speed_up": 3.0, "speed_down": 2.5, "acceleration": 10.0, "floor": 1.0,
                "ceiling": 151.0, "geofence": 3.0, "separation": 2.0}[kind]
    assert v.value == pytest.approx(expected, rel=1e-3)
    assert not report.ok


def test_a_show_that_needs_layers_gets_them_or_is_refused(tmp_path):
    """Homes on an east-west row 3 m apart, targets on a north-south row 3.5 m apart, lying flat: every
    straight pair of moves is perpendicular and dips to 2.3 m. Repair stacks them; without it, refused.
    (No tracking allowance: the 3 m minimum is all that is checked.)"""
    config = FleetConfig.from_dict({
        "vehicles": [{"url": f"udpin://127.0.0.1:{14540 + i}", "sysid": i + 1, "home": {"east": 3.0 * i, "north": 0}}
                     for i in range(5)],
        "show": {"plane": "horizontal", "altitude": 10, "size": 14, "center": [6, 20]},
        "limits": {"tracking_allowance": 0.0}})
    line = Formation(positions=np.stack([np.full(5, 50.0), np.linspace(10, 90, 5)], axis=1), prompt="a line", score=0)
    repaired = plan_show(config, [line])
    assert repaired.safety.ok, [v.describe(repaired.names) for v in repaired.safety.violations]
    transit = next(p for p in repaired.phases if p.name == "transit")
    assert transit.layers >= 2
    assert repaired.safety.min_distance >= 3.0
    raw = plan_show(config, [line], PlanOptions(repair=False))
    assert any(v.kind == "separation" for v in raw.safety.violations)
    with pytest.raises(UserError, match="plan refused"):
        write_outputs(raw, tmp_path / "raw")
