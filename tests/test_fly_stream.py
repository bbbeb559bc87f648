"""The plan as the manager streams it: plan clock, hover points, NED setpoints, stretches to skip."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from clipswarm_gcs.fleet_file import FleetConfig
from clipswarm_gcs.fleet.manager import check_flyable
from clipswarm_gcs.fleet.events import FlightSink
from clipswarm_gcs.fleet.stream import Descent, PlanClock, PlanPath, SetpointStream
from clipswarm_gcs.fleet.vehicle import VehicleState
from clipswarm_gcs.errors import UserError
from clipswarm_gcs.formation.types import Formation
from clipswarm_gcs.frames import enu_to_ned
from clipswarm_gcs.mission.analysis import references
from clipswarm_gcs.planning.planner import plan_show
from clipswarm_gcs.sitl.section import sitl_fleet_config


@pytest.fixture(scope="module")
def path():
    fleet = sitl_fleet_config({
        "sitl": {"count": 6, "spacing": 4.0},
        "show": {"origin": {"lat": 47.4, "lon": 8.5, "alt": 400}, "plane": "vertical", "center": [0, 8],
                 "altitude": 7, "size": 8, "hold": 3, "layer_spacing": 2.5},
        "limits": {"min_separation": 2, "max_speed_xy": 4, "max_speed_up": 3, "max_speed_down": 3,
                   "max_acceleration": 3, "min_altitude": 2.5}})
    diamond = Formation(positions=np.array([(50, 90), (10, 50), (50, 10), (90, 50), (50, 50)], float),
                        prompt="a diamond", score=1.0)
    return PlanPath(plan_show(fleet, [diamond]))  # 6 vehicles, 5 fly


def test_plan_clock_runs_freezes_and_runs_back():
    c = PlanClock(2.0)
    assert c(100.0) == (2.0, 0.0)
    c.run(10.0, 2.0, 1.0, stop_at=5.0)
    assert c(11.5) == (3.5, 1.0) and not c.reached(11.5)
    assert c(20.0) == (5.0, 0.0) and c.reached(20.0)
    c.run(20.0, 5.0, 1.0, stop_at=9.0)
    assert c.freeze(21.0) == 6.0 and c(30.0) == (6.0, 0.0)
    c.run(30.0, 6.0, -1.0, stop_at=4.0)
    assert c(31.0) == (5.0, -1.0)
    assert c(40.0) == (4.0, 0.0)
    c.run(50.0, 6.0, 1.0, stop_at=9.0)
    assert c.ahead(50.0, 0.5) == (6.5, 1.0) and c.ahead(58.8, 0.5) == (9.0, 0.0)
    c.run(60.0, 6.0, -1.0, stop_at=4.0)
    assert c.ahead(60.0, 0.5) == (5.5, -1.0)
    c.freeze(61.0)
    assert c.ahead(70.0, 0.5) == c(70.0) == (5.0, 0.0)


def test_path_flies_from_the_first_hover_to_the_last(path):
    plan = path.plan
    assert path.sysids == [s for s, a in zip(plan.sysids, plan.active) if a] and len(path.sysids) == 5
    phases = {p.name: p for p in plan.phases}
    assert path.start == phases["takeoff"].t_end and path.end == phases["land"].t_start
    rows = [plan.sysids.index(s) for s in path.sysids]
    pos, vel, _ = path.ned_state(path.start)
    assert pos.shape == (5, 3) and np.allclose(vel, 0.0, atol=1e-6)
    # straight above home: NED north/east 0, and up by the take-off altitude
    assert np.allclose(pos[:, :2], 0.0, atol=1e-6)
    np.testing.assert_allclose(-pos[:, 2], path.takeoff_altitudes, atol=1e-6)
    assert (path.takeoff_altitudes >= plan.limits["min_altitude"]).all()
    t = phases["hold"].t_start + 1.0
    expected = enu_to_ned(plan.state_at(t)[0], plan.homes)[rows]
    np.testing.assert_allclose(path.ned_state(t)[0], expected)
    assert path.origins[plan.sysids[0]].tolist() == plan.homes[0].tolist()


def test_still_until_skips_the_hold_only(path):
    phases = {p.name: p for p in path.plan.phases}
    hold = phases["hold"]
    assert path.still_until(hold.t_end - 0.3) == pytest.approx(hold.t_start)
    mid_transit = (phases["transit"].t_start + phases["transit"].t_end) / 2
    assert path.still_until(mid_transit) == mid_transit
    assert path.still_until(path.start) == path.start


def test_check_flyable_allows_one_port_for_many_sysids():
    shared = sitl_fleet_config({"sitl": {"count": 3, "single_port": True}})
    check_flyable(shared)  # PX4's layout past 10 instances: one URL, sysids tell them apart
    with pytest.raises(UserError, match="both have sysid 2"):
        check_flyable(FleetConfig.from_dict({"vehicles": [
            {"name": "a", "url": "udpin://127.0.0.1:14540", "sysid": 2, "home": {"east": 0, "north": 0}},
            {"name": "b", "url": "udpin://127.0.0.1:14541", "sysid": 2, "home": {"east": 5, "north": 0}}]}))


class Sent(FlightSink):
    """The setpoint rows the stream hands the record."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []

    def setpoints(self, t, sysids, plan_t, neds, vels, accs) -> None:
        self.rows.extend(zip(sysids, plan_t, neds, vels, accs))


class Radio:
    """A vehicle as the stream sees it: its state, and the last setpoint it was sent."""

    def __init__(self, sysid: int) -> None:
        self.sysid = sysid
        self.state = VehicleState(sysid, f"v{sysid}")
        self.sent: tuple | None = None

    def send_setpoint(self, ned, vel, acc, yaw_deg, meant=None) -> None:
        self.sent = (list(ned), list(vel), list(acc))
        self.state.setpoint = ned if meant is None else meant  # as Vehicle.send_setpoint does


def streaming(path, lead_s: float):
    now = [0.0]
    radios = [Radio(s) for s in path.sysids]
    feed = Sent()
    stream = SetpointStream(radios, path, feed, lambda: now[0], 20.0, drag=1.0, lead_s=lead_s)
    stream.follow(path.sysids)
    return stream, radios, feed, now


def mid_transit(path) -> float:
    phases = {p.name: p for p in path.plan.phases}
    return (phases["transit"].t_start + phases["transit"].t_end) / 2


def test_without_lead_the_plan_itself_is_sent(path):
    stream, radios, feed, now = streaming(path, 0.0)
    t = mid_transit(path)
    stream.plan_clock.run(0.0, t, 1.0, stop_at=path.end)
    stream.tick()
    pos, vel, acc = path.ned_state(t)
    for i, r in enumerate(radios):
        np.testing.assert_allclose(r.sent[0], pos[i])
        np.testing.assert_allclose(r.sent[1], vel[i])
        np.testing.assert_allclose(r.sent[2], acc[i] + 1.0 * vel[i])
        assert r.state.setpoint == r.sent[0]
    assert all(row[1] == t for row in feed.rows)


def test_with_lead_the_plan_ahead_is_sent_and_tracking_is_from_the_reference(path):
    stream, radios, feed, now = streaming(path, 0.4)
    t = mid_transit(path)
    stream.plan_clock.run(0.0, t, 1.0, stop_at=path.end)
    stream.tick()
    ahead, vel, _ = path.ned_state(t + 0.4)
    reference = path.ned_state(t)[0]
    assert np.linalg.norm(ahead - reference, axis=1).max() > 0.1  # the lead is not lost in rounding
    for i, r in enumerate(radios):
        np.testing.assert_allclose(r.sent[0], ahead[i])
        np.testing.assert_allclose(r.sent[1], vel[i])
        np.testing.assert_allclose(r.state.setpoint, reference[i])  # what the error is measured from
    assert all(row[1] == t for row in feed.rows)  # the record: what was sent, at the reference's plan time
    # running back, the lead points back along the plan, with the velocities reversed
    stream.plan_clock.run(0.0, t, -1.0, stop_at=path.start)
    stream.tick()
    behind, vel, _ = path.ned_state(t - 0.4)
    np.testing.assert_allclose(radios[0].sent[0], behind[0])
    np.testing.assert_allclose(radios[0].sent[1], -vel[0])
    # frozen, and at the end of the plan, the point itself
    stream.plan_clock.run(0.0, t, 0.0)
    stream.tick()
    np.testing.assert_allclose(radios[0].sent[0], reference[0])
    stream.plan_clock.run(0.0, path.end - 0.1, 1.0, stop_at=path.end)
    stream.tick()
    np.testing.assert_allclose(radios[0].sent[0], path.ned_state(path.end)[0][0])
    assert radios[0].sent[1] == [0.0, 0.0, 0.0]


def test_a_hold_is_sent_as_it_is_with_lead(path):
    stream, radios, feed, now = streaming(path, 0.4)
    stream.plan_clock.run(0.0, mid_transit(path), 1.0, stop_at=path.end)
    stream.hold(radios[1].sysid, [1.0, 2.0, -3.0])
    stream.tick()
    assert radios[1].sent == ([1.0, 2.0, -3.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert radios[1].state.setpoint == [1.0, 2.0, -3.0]


def test_a_descent_sinks_over_its_point_to_below_the_ground(path):
    stream, radios, feed, now = streaming(path, 0.0)
    stream.plan_clock.run(0.0, path.end, 0.0)
    stream.tick()
    over = list(radios[0].sent[0])
    stream.descend(radios[0].sysid, 0.7, 0.5)
    assert stream.streamed(radios[0].sysid) and radios[0].sysid not in stream.following()
    now[0] = 1.0
    stream.tick()
    ned, vel, _ = radios[0].sent
    assert ned[:2] == over[:2] and ned[2] == pytest.approx(over[2] + 0.7) and vel == [0.0, 0.0, 0.7]
    stream.pause_descent(radios[0].sysid, True)  # pushed off its point: it stops sinking ...
    now[0] = 2.0
    stream.tick()
    ned, vel, _ = radios[0].sent
    assert ned[2] == pytest.approx(over[2] + 0.7) and vel == [0.0, 0.0, 0.0]
    stream.pause_descent(radios[0].sysid, False)  # ... and sinks on from there once back
    now[0] = 2.5
    stream.tick()
    ned, vel, _ = radios[0].sent
    assert ned[2] == pytest.approx(over[2] + 0.7 + 0.35) and vel == [0.0, 0.0, 0.7]
    now[0] = 60.0
    stream.tick()
    assert radios[0].sent[0][2] == 0.5 and radios[0].sent[1] == [0.0, 0.0, 0.7]
    stream.release(radios[0].sysid)
    assert not stream.streamed(radios[0].sysid)


def test_a_record_sent_ahead_is_measured_from_the_plan_at_its_plan_times(path):
    """What the record keeps of a setpoint is what was sent; with a lead, the reference is the plan."""
    plan = path.plan
    stream, radios, feed, now = streaming(path, 0.1)
    t = mid_transit(path)
    stream.plan_clock.run(0.0, t, 1.0, stop_at=path.end)
    stream.tick()
    stream.hold(radios[0].sysid, [1.0, 2.0, -3.0])
    stream.tick()
    sid = radios[0].sysid
    rows = np.array([[0.0, pt, *ned, *vel, *acc] for s, pt, ned, vel, acc in feed.rows if s == sid])
    for lead, expected in ((0.1, path.ned_state(t)[0][0]), (0.0, path.ned_state(t + 0.1)[0][0])):
        rec = SimpleNamespace(plan=plan.to_dict(), fleet={"config": {"airframe": {"lead_s": lead}}})
        meant = references(rec, sid, rows)
        np.testing.assert_allclose(meant[0, 1:], expected, atol=1e-9)
        assert meant[1, 1:].tolist() == [1.0, 2.0, -3.0]  # a hold is where it was meant to be


def test_a_paused_descent_holds_the_vehicle_where_it_is_not_at_the_setpoint_below_it():
    descent = Descent(1.0, 2.0, -1.2, since=0.0, speed=0.7, below=0.5)
    assert descent.setpoint(1.0) == ([1.0, 2.0, pytest.approx(-0.5)], [0.0, 0.0, 0.7])
    descent.pause(1.0, True, vehicle_d=-0.8)  # the vehicle lags 0.3 m above its sinking setpoint
    assert descent.setpoint(2.0) == ([1.0, 2.0, -0.8], [0.0, 0.0, 0.0])
    descent.pause(3.0, False)
    assert descent.setpoint(3.5)[0][2] == pytest.approx(-0.8 + 0.35)
    low = Descent(0.0, 0.0, -1.2, since=0.0, speed=0.7, below=0.5)
    low.pause(1.0, True, vehicle_d=-0.3)  # below its setpoint (pushed down): held at the setpoint, not lower
    assert low.setpoint(1.5)[0][2] == pytest.approx(-0.5)
    assert low.setpoint(9.0)[0][2] == pytest.approx(-0.5)
