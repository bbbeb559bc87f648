"""A point mass that flies like a small quadcopter under PX4's position controller.

It tracks position and/or velocity targets per axis the way PX4's multicopter
position control does (P on position plus velocity feed-forward), within speed,
climb and acceleration limits, and brakes along a square-root profile so that
it stops on a target without overshoot. The ground is the plane z = 0 of the
vehicle's local NED frame (z down). Without thrust it falls. Roll and pitch
follow from the horizontal acceleration, so the reported attitude is plausible.

Plain floats on purpose: one step costs microseconds, which is what lets one
process fly hundreds of these (see scripts/bench_sim.py). Everything is
deterministic: the same steps give the same states.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

GRAVITY = 9.80665
NAN = float("nan")
NO_TARGET = (NAN, NAN, NAN)
GROUND_EPS_M = 0.01
BRAKE_MARGIN = 0.8  # brake at this fraction of the acceleration limit
FALL_DRAG = 0.3  # 1/s, horizontal drag of an unpowered airframe


@dataclass(frozen=True)
class Limits:
    """What the controller may ask of the airframe (PX4's MPC_* parameters)."""

    xy_speed: float = 12.0
    up_speed: float = 3.0
    down_speed: float = 1.5
    xy_acc: float = 5.0
    up_acc: float = 4.0
    down_acc: float = 3.0
    xy_gain: float = 0.95
    z_gain: float = 1.0
    yaw_rate: float = math.radians(45.0)


@dataclass(frozen=True)
class Target:
    """A setpoint in local NED; NaN in a component means "not controlled"."""

    position: tuple[float, float, float] = NO_TARGET
    velocity: tuple[float, float, float] = NO_TARGET
    acceleration: tuple[float, float, float] = NO_TARGET
    yaw: float = NAN

    @classmethod
    def hold(cls, position: tuple[float, float, float], yaw: float = NAN) -> Target:
        return cls(position=position, yaw=yaw)


class PointMass:
    """Position, velocity and attitude of one vehicle, stepped by `step`."""

    def __init__(self, yaw: float = 0.0) -> None:
        self.pos = [0.0, 0.0, 0.0]
        self.vel = [0.0, 0.0, 0.0]
        self.acc = [0.0, 0.0, 0.0]
        self.yaw = yaw
        self.roll = 0.0
        self.pitch = 0.0
        self.rates = (0.0, 0.0, 0.0)

    @property
    def on_ground(self) -> bool:
        return self.pos[2] >= -GROUND_EPS_M

    @property
    def height(self) -> float:
        """Metres above the ground (of the local origin)."""
        return -self.pos[2]

    def step(self, dt: float, target: Target | None, limits: Limits) -> None:
        """Advance `dt` seconds flying to `target`; None means motors off."""
        if dt <= 0.0:
            return
        if target is None:
            if self.on_ground and self.vel == [0.0, 0.0, 0.0]:
                return
            acc = [-FALL_DRAG * self.vel[0], -FALL_DRAG * self.vel[1], GRAVITY]
        else:
            acc = self._control(dt, target, limits)
        vel, pos = self.vel, self.pos
        for i in range(3):
            vel[i] += acc[i] * dt
            pos[i] += vel[i] * dt
        if pos[2] >= 0.0:  # the ground holds it
            pos[2] = 0.0
            if vel[2] > 0.0:
                vel[2] = 0.0
            if target is None or vel[2] >= 0.0:
                vel[0] = vel[1] = 0.0
                acc = [0.0, 0.0, 0.0]
        self.acc = acc
        self._attitude(dt, target, limits)

    def _control(self, dt: float, t: Target, lim: Limits) -> list[float]:
        """Acceleration that tracks the target within the limits (one axis at a time, unrolled for speed)."""
        (px, py, pz), (vx, vy, vz), (ax, ay, az) = t.position, t.velocity, t.acceleration
        pos, vel = self.pos, self.vel
        ex = px - pos[0] if px == px else 0.0  # x == x: finite (NaN means "not controlled")
        ey = py - pos[1] if py == py else 0.0
        ez = pz - pos[2] if pz == pz else 0.0
        dx = vx if vx == vx else 0.0
        dy = vy if vy == vy else 0.0
        dz = vz if vz == vz else 0.0
        # horizontal: shape the position error as one vector so moves are straight
        e_xy = math.hypot(ex, ey)
        if e_xy > 0.0:
            gain = min(lim.xy_gain, math.sqrt(2.0 * BRAKE_MARGIN * lim.xy_acc / e_xy))
            dx += gain * ex
            dy += gain * ey
        if ez != 0.0:
            brake = lim.up_acc if ez > 0.0 else lim.down_acc  # stopping a descent takes upward thrust
            dz += ez * min(lim.z_gain, math.sqrt(2.0 * BRAKE_MARGIN * brake / abs(ez)))
        s_xy = math.hypot(dx, dy)
        if s_xy > lim.xy_speed:
            dx *= lim.xy_speed / s_xy
            dy *= lim.xy_speed / s_xy
        dz = min(max(dz, -lim.up_speed), lim.down_speed)
        acc_x = ax if px != px and vx != vx and ax == ax else (dx - vel[0]) / dt
        acc_y = ay if py != py and vy != vy and ay == ay else (dy - vel[1]) / dt
        acc_z = az if pz != pz and vz != vz and az == az else (dz - vel[2]) / dt
        a_xy = math.hypot(acc_x, acc_y)
        if a_xy > lim.xy_acc:
            acc_x *= lim.xy_acc / a_xy
            acc_y *= lim.xy_acc / a_xy
        return [acc_x, acc_y, min(max(acc_z, -lim.up_acc), lim.down_acc)]

    def _attitude(self, dt: float, target: Target | None, lim: Limits) -> None:
        roll0, pitch0, yaw0 = self.roll, self.pitch, self.yaw
        if target is not None and target.yaw == target.yaw:
            err = math.remainder(target.yaw - self.yaw, math.tau)
            step = lim.yaw_rate * dt
            self.yaw = math.remainder(self.yaw + max(-step, min(step, err)), math.tau)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        forward = self.acc[0] * c + self.acc[1] * s
        right = -self.acc[0] * s + self.acc[1] * c
        self.pitch = -math.atan2(forward, GRAVITY)
        self.roll = math.atan2(right, GRAVITY)
        self.rates = ((self.roll - roll0) / dt, (self.pitch - pitch0) / dt,
                      math.remainder(self.yaw - yaw0, math.tau) / dt)

    def quaternion(self) -> tuple[float, float, float, float]:
        """Attitude as (w, x, y, z), body FRD to local NED, from ZYX Euler angles."""
        cr, sr = math.cos(self.roll / 2), math.sin(self.roll / 2)
        cp, sp = math.cos(self.pitch / 2), math.sin(self.pitch / 2)
        cy, sy = math.cos(self.yaw / 2), math.sin(self.yaw / 2)
        return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


class Battery:
    """State of charge that drains slowly in flight, with a LiPo-like voltage."""

    HOVER_ENDURANCE_S = 1200.0
    IDLE_DRAIN_PER_S = 1.0 / 36000.0  # avionics only: ten hours to empty
    HOVER_CURRENT_A = 12.0
    IDLE_CURRENT_A = 0.3

    def __init__(self, remaining: float, cells: int = 4) -> None:
        self.remaining = remaining
        self.cells = cells
        self.current_a = self.IDLE_CURRENT_A
        self.consumed_mah = 0.0

    def step(self, dt: float, flying: bool) -> None:
        drain = 1.0 / self.HOVER_ENDURANCE_S if flying else self.IDLE_DRAIN_PER_S
        self.remaining = max(0.0, self.remaining - drain * dt)
        self.current_a = self.HOVER_CURRENT_A if flying else self.IDLE_CURRENT_A
        self.consumed_mah += self.current_a * dt / 3.6

    @property
    def cell_voltage(self) -> float:
        return 3.5 + 0.7 * self.remaining

    @property
    def voltage(self) -> float:
        return self.cells * self.cell_voltage
