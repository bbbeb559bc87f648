"""The fake vehicle's point mass, battery and map projection, stepped by hand."""

import math

import pytest

from clipswarm_gcs.sim.dynamics import NAN, Battery, Limits, PointMass, Target
from clipswarm_gcs.sim.geo import GeoPoint, project, reproject

pytestmark = pytest.mark.timeout(30)

DT = 0.01


def fly(body: PointMass, target: Target | None, seconds: float, limits: Limits = Limits()) -> list[tuple]:
    trace = []
    for _ in range(round(seconds / DT)):
        body.step(DT, target, limits)
        trace.append((tuple(body.pos), tuple(body.vel)))
    return trace


def test_reaches_a_position_within_limits_without_overshoot():
    body = PointMass()
    body.pos = [0.0, 0.0, -5.0]
    limits = Limits(xy_speed=4.0, up_speed=2.0, down_speed=1.0)
    trace = fly(body, Target.hold((20.0, -10.0, -8.0)), 20.0, limits)
    assert math.dist(body.pos, (20.0, -10.0, -8.0)) < 0.05
    assert max(math.hypot(v[0], v[1]) for _, v in trace) <= 4.0 + 1e-9
    assert min(v[2] for _, v in trace) >= -2.0 - 1e-9  # climb limit (z down)
    assert max(p[0] for p, _ in trace) < 20.0 + 0.05  # brakes onto the target


def test_tracks_a_velocity_and_holds_an_uncontrolled_axis():
    body = PointMass()
    body.pos = [0.0, 0.0, -5.0]
    fly(body, Target(velocity=(2.0, NAN, NAN)), 5.0)
    assert body.vel[0] == pytest.approx(2.0)
    assert body.vel[1] == pytest.approx(0.0) and body.pos[2] == pytest.approx(-5.0)


def test_acceleration_is_limited():
    body = PointMass()
    body.pos = [0.0, 0.0, -5.0]
    limits = Limits(xy_acc=2.0)
    fly(body, Target.hold((100.0, 0.0, -5.0)), 0.5, limits)
    assert body.vel[0] == pytest.approx(1.0, abs=0.03)  # 2 m/s^2 for 0.5 s


def test_without_thrust_it_falls_and_stops_on_the_ground():
    body = PointMass()
    body.pos = [0.0, 0.0, -10.0]
    body.vel = [3.0, 0.0, 0.0]
    fly(body, None, 3.0)
    assert body.on_ground and body.vel == [0.0, 0.0, 0.0]
    assert body.pos[0] > 0.0


def test_it_cannot_go_below_the_ground():
    body = PointMass()
    body.pos = [0.0, 0.0, -1.0]
    fly(body, Target.hold((5.0, 0.0, 50.0)), 5.0)
    assert body.pos[2] == 0.0


def test_same_steps_same_states():
    def run():
        body = PointMass()
        fly(body, Target.hold((3.0, 4.0, -5.0), yaw=1.0), 4.0)
        return tuple(body.pos), tuple(body.vel), body.yaw, body.quaternion()

    assert run() == run()


def test_tilt_follows_acceleration_and_the_quaternion_is_unit():
    body = PointMass()
    body.pos = [0.0, 0.0, -5.0]
    body.step(DT, Target.hold((50.0, 0.0, -5.0)), Limits())
    assert body.pitch < 0.0  # nose down to speed up north (yaw 0)
    assert math.isclose(sum(c * c for c in body.quaternion()), 1.0)


def test_yaw_turns_at_the_yaw_rate():
    body = PointMass()
    body.pos = [0.0, 0.0, -5.0]
    fly(body, Target.hold((0.0, 0.0, -5.0), yaw=math.pi / 2), 1.0, Limits(yaw_rate=math.radians(45)))
    assert body.yaw == pytest.approx(math.radians(45), abs=0.01)


def test_battery_drains_slowly_in_flight():
    battery = Battery(1.0)
    for _ in range(600):
        battery.step(1.0, flying=True)
    assert 0.4 < battery.remaining < 0.6  # ten minutes take about half
    idle = Battery(1.0)
    idle.step(600.0, flying=False)
    assert idle.remaining > 0.98
    assert battery.voltage < idle.voltage


def test_projection_round_trips_and_matches_distances():
    ref = GeoPoint(47.397742, 8.545594, 488.0)
    lat, lon = reproject(ref.lat_deg, ref.lon_deg, 300.0, -150.0)
    north, east = project(ref.lat_deg, ref.lon_deg, lat, lon)
    assert north == pytest.approx(300.0, abs=1e-6) and east == pytest.approx(-150.0, abs=1e-6)
    assert (lat - ref.lat_deg) * math.pi / 180 * 6371000.0 == pytest.approx(300.0, rel=1e-4)
