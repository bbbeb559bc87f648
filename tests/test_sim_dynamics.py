"""The fake vehicle's flight model (PX4's position control), battery and map projection, stepped by hand."""

import math
import random

import numpy as np
import pytest

from clipswarm_gcs.frames import GeoPoint, project, reproject
from clipswarm_gcs.sitl.fake.dynamics import NAN, Airframe, Battery, ControlParams, DelayLine, Multicopter, Target

pytestmark = pytest.mark.timeout(30)

DT = 0.01


def hovering(at=(0.0, 0.0, -5.0)) -> Multicopter:
    body = Multicopter()
    body.pos = list(at)
    body.thrust = [0.0, 0.0, -9.80665]
    return body


def fly(body: Multicopter, target: Target | None, seconds: float, params: ControlParams = ControlParams()) -> list[tuple]:
    trace = []
    for _ in range(round(seconds / DT)):
        body.step(DT, target, params)
        trace.append((tuple(body.pos), tuple(body.vel)))
    return trace


def test_smooth_targets_arrive_within_the_speed_caps():
    body = hovering()
    params = ControlParams(xy_speed=4.0, up_speed=2.0, down_speed=1.0)
    trace = fly(body, Target.hold((20.0, -10.0, -8.0)), 25.0, params)
    assert math.dist(body.pos, (20.0, -10.0, -8.0)) < 0.05
    assert max(math.hypot(v[0], v[1]) for _, v in trace) <= 4.0 + 0.05
    assert min(v[2] for _, v in trace) >= -2.0 - 0.05  # climb cap (z down)
    assert max(p[0] for p, _ in trace) < 20.0 + 1.0  # brakes onto it (the drag integral unwinds a little past)


def test_a_position_step_overshoots_as_px4s_does():
    """PX4's velocity integral carries the drag during the move, and unwinds past the target after it."""
    body = hovering()
    trace = fly(body, Target(position=(5.0, 0.0, -5.0)), 8.0)
    peak_speed = max(v[0] for _, v in trace)
    assert 1.8 < peak_speed < 3.5  # PX4 SITL: 2.5 m/s on a 5 m step
    assert max(p[0] for p, _ in trace) > 5.1


def test_the_lag_of_a_move_is_the_drags():
    """A 15 m move at up to 3 m/s. PX4 SITL lags 1.8-2.2 m with velocity feed-forward and still
    1.2-1.3 m with the acceleration too: SIH's drag is what no feed-forward of the plan carries."""
    def worst(with_acc: bool, drag: float = 0.0) -> float:
        body, err = hovering((0.0, 0.0, -10.0)), 0.0
        T = 8.0
        for k in range(round(T / DT) + 200):
            t = min(k * DT, T)
            s = t / T
            x = 15.0 * (10 * s**3 - 15 * s**4 + 6 * s**5)
            v = 15.0 * (30 * s**2 - 60 * s**3 + 30 * s**4) / T
            a = 15.0 * (60 * s - 180 * s**2 + 120 * s**3) / T**2
            ff = a + drag * v if with_acc else NAN
            body.step(DT, Target((x, 0.0, -10.0), (v, 0.0, 0.0), (ff, NAN, NAN)), ControlParams())
            err = max(err, math.dist(body.pos, (x, 0.0, -10.0)))
        return err

    assert worst(False) > 1.2
    assert 0.6 * worst(False) < worst(True) < worst(False)
    assert worst(True, drag=Airframe().drag) < 0.5 * worst(True)


def test_descent_is_capped_at_mpc_z_vel_max_dn():
    body = hovering((0.0, 0.0, -20.0))
    trace = fly(body, Target(position=(0.0, 0.0, -5.0)), 6.0, ControlParams(down_speed=1.5))
    assert max(v[2] for _, v in trace) < 1.5 + 0.05


def test_tilt_is_limited_by_mpc_tiltmax_air():
    body = hovering()
    params = ControlParams(tilt_max=math.radians(20.0))
    trace = fly(body, Target(velocity=(12.0, NAN, NAN)), 1.0, params)
    assert abs(body.pitch) <= math.radians(20.0) + 1e-6
    assert trace[-1][1][0] < 12.0  # still speeding up: the tilt limit caps the acceleration


def test_with_an_rng_it_hovers_off_a_still_setpoint_as_px4_sitl_does():
    """PX4 SITL, last 6 s of the shows' holds: 0.34-0.36 m mean off, 0.07 m RMS vertically."""
    def offsets(rng):
        body = Multicopter(rng=rng)
        body.pos, body.thrust = [0.0, 0.0, -10.0], [0.0, 0.0, -9.80665]
        still = Target((0.0, 0.0, -10.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        out = []
        for k in range(round(300 / 0.02)):
            body.step(0.02, still, ControlParams())
            out.append((body.pos[0], body.pos[1], body.pos[2] + 10.0))
        return np.array(out[1000:])

    wander = offsets(random.Random(3))
    assert 0.25 < np.linalg.norm(wander, axis=1).mean() < 0.45
    assert 0.03 < np.sqrt(np.mean(wander[:, 2] ** 2)) < 0.12
    assert np.abs(offsets(None)).max() < 1e-9  # without an rng: the mean model, exactly on it


def test_setpoints_reach_the_controller_after_the_latency():
    line = DelayLine(0.1)
    first, second = Target(position=(1.0, 0.0, 0.0)), Target(position=(2.0, 0.0, 0.0))
    line.push(first, 0.0)
    line.push(second, 0.05)
    assert line.at(0.09) is None
    assert line.at(0.1) is first
    assert line.at(0.2) is second


def test_without_thrust_it_falls_and_stops_on_the_ground():
    body = Multicopter()
    body.pos = [0.0, 0.0, -10.0]
    body.vel = [3.0, 0.0, 0.0]
    fly(body, None, 3.0)
    assert body.on_ground and body.vel == [0.0, 0.0, 0.0]
    assert body.pos[0] > 0.0


def test_it_cannot_go_below_the_ground():
    body = Multicopter()
    body.pos = [0.0, 0.0, -1.0]
    fly(body, Target.hold((5.0, 0.0, 50.0)), 5.0)
    assert body.pos[2] == 0.0


def test_same_steps_same_states():
    def run():
        body = Multicopter(airframe=Airframe())
        fly(body, Target.hold((3.0, 4.0, -5.0), yaw=1.0), 4.0)
        return tuple(body.pos), tuple(body.vel), body.yaw, body.quaternion()

    assert run() == run()


def test_tilt_follows_acceleration_and_the_quaternion_is_unit():
    body = hovering()
    fly(body, Target.hold((50.0, 0.0, -5.0)), 0.3)
    assert body.pitch < 0.0  # nose down to speed up north (yaw 0)
    assert math.isclose(sum(c * c for c in body.quaternion()), 1.0)


def test_yaw_turns_at_the_yaw_rate():
    body = hovering()
    fly(body, Target.hold((0.0, 0.0, -5.0), yaw=math.pi / 2), 1.0, ControlParams(yaw_rate=math.radians(45)))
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
    lat, lon = reproject(ref.lat, ref.lon, 300.0, -150.0)
    north, east = project(ref.lat, ref.lon, lat, lon)
    assert north == pytest.approx(300.0, abs=1e-6) and east == pytest.approx(-150.0, abs=1e-6)
    assert (lat - ref.lat) * math.pi / 180 * 6371000.0 == pytest.approx(300.0, rel=1e-4)
