"""A multicopter flown by PX4's position-control chain, calibrated against PX4 SITL (SIH).

The controller is PX4's `PositionControl` (mc_pos_control) with its parameter names and
defaults: a P loop on position (MPC_XY_P, MPC_Z_P) adds to the velocity feed-forward,
within the speed caps (MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP/DN); a PID on velocity
(MPC_XY_VEL_P/I/D_ACC, MPC_Z_VEL_P/I/D_ACC) adds to the acceleration feed-forward; the
acceleration becomes a thrust vector within the tilt limit (MPC_TILTMAX_AIR) and the
thrust limits (MPC_THR_MIN/MAX, MPC_THR_XY_MARG), with PX4's anti-windup. What PX4 and
its SIH airframe add after the controller is lumped into three numbers fitted to real
SITL flights (`Airframe`, see scripts/fidelity.py): the latency from a setpoint leaving
the ground station to the controller acting on it, the lag of attitude and thrust, and
the airframe's linear drag (SIH_KDV / SIH_MASS).

PX4's auto modes (takeoff, hold, land, return) fly smoothed trajectories of their own;
a `Target` marked `smooth` gets that: the position loop brakes along a square-root
profile within MPC_ACC_HOR, so the vehicle stops on the target without overshoot.

Plain floats on purpose: one step costs microseconds, which is what lets one process
fly a hundred of these (scripts/bench_sim.py). Deterministic: the same steps give the
same states. The ground is the plane z = 0 of the vehicle's local NED frame (z down).
"""

from __future__ import annotations

import math
import random
from collections import deque
from dataclasses import dataclass

GRAVITY = 9.80665
NAN = float("nan")
NO_TARGET = (NAN, NAN, NAN)
GROUND_EPS_M = 0.01
BRAKE_MARGIN = 0.8  # smoothed targets brake at this fraction of MPC_ACC_HOR
FALL_DRAG = 0.3  # 1/s, horizontal drag of an unpowered airframe


@dataclass(frozen=True)
class ControlParams:
    """PX4's multicopter position-control parameters (MPC_*), PX4's defaults."""

    xy_p: float = 0.95  # MPC_XY_P, 1/s
    z_p: float = 1.0  # MPC_Z_P, 1/s
    xy_vel_p: float = 1.8  # MPC_XY_VEL_P_ACC, 1/s
    xy_vel_i: float = 0.4  # MPC_XY_VEL_I_ACC, 1/s^2
    xy_vel_d: float = 0.2  # MPC_XY_VEL_D_ACC
    z_vel_p: float = 4.0  # MPC_Z_VEL_P_ACC
    z_vel_i: float = 2.0  # MPC_Z_VEL_I_ACC
    z_vel_d: float = 0.0  # MPC_Z_VEL_D_ACC
    xy_speed: float = 12.0  # MPC_XY_VEL_MAX, m/s
    up_speed: float = 3.0  # MPC_Z_VEL_MAX_UP, m/s
    down_speed: float = 1.5  # MPC_Z_VEL_MAX_DN, m/s
    tilt_max: float = math.radians(45.0)  # MPC_TILTMAX_AIR
    thr_hover: float = 0.5  # MPC_THR_HOVER (the estimate SIH converges to)
    thr_min: float = 0.12  # MPC_THR_MIN
    thr_max: float = 1.0  # MPC_THR_MAX
    thr_xy_marg: float = 0.3  # MPC_THR_XY_MARG
    smooth_acc: float = 3.0  # MPC_ACC_HOR, m/s^2: how hard auto modes brake horizontally
    smooth_up_acc: float = 4.0  # MPC_ACC_UP_MAX, m/s^2: ... and stop a climb
    smooth_down_acc: float = 3.0  # MPC_ACC_DOWN_MAX, m/s^2: ... and stop a descent
    yaw_rate: float = math.radians(45.0)  # MPC_YAWRAUTO_MAX


@dataclass(frozen=True)
class Airframe:
    """What PX4 SITL adds after the position controller, fitted to its flights (scripts/fidelity.py)."""

    latency: float = 0.1  # s from a setpoint sent to the controller acting on it
    tau: float = 0.2  # s, first-order lag of attitude and thrust
    drag: float = 1.0  # 1/s, linear drag per unit mass: SIH_KDV / SIH_MASS (SIH's defaults give 1.0)
    land_drift: float = 0.02  # m/s PX4's land mode wanders sideways (SITL: 0.1-0.9 m over 15-35 s)
    wander_xy: float = 0.7  # m/s^2 RMS per horizontal axis, and
    wander_z: float = 0.7  # m/s^2 vertically, of a slow random push (time constant `wander_tau`)
    wander_tau: float = 5.0  # s: SIH's sensor noise through PX4's estimator, lumped. PX4 SITL hovers
    # 0.34-0.36 m (mean) off a still setpoint, RMS 0.2-0.35 m per horizontal axis and 0.07 m vertically


@dataclass(frozen=True)
class Target:
    """A setpoint in local NED; NaN in a component means "not controlled".

    `smooth` asks for an auto mode's trajectory to the position instead of a step."""

    position: tuple[float, float, float] = NO_TARGET
    velocity: tuple[float, float, float] = NO_TARGET
    acceleration: tuple[float, float, float] = NO_TARGET
    yaw: float = NAN
    smooth: bool = False

    @classmethod
    def hold(cls, position: tuple[float, float, float], yaw: float = NAN) -> Target:
        """Fly smoothly to a point and stay there, as PX4's auto modes do."""
        return cls(position=position, yaw=yaw, smooth=True)


class DelayLine:
    """Setpoints reach the controller `latency` seconds after they arrive, in order."""

    def __init__(self, latency: float) -> None:
        self.latency = latency
        self._queue: deque[tuple[float, Target]] = deque()
        self.current: Target | None = None  # what the controller acts on now
        self.newest: Target | None = None  # the last one pushed, whether or not it has arrived

    def push(self, target: Target, now: float) -> None:
        self._queue.append((now + self.latency, target))
        self.newest = target

    def at(self, now: float) -> Target | None:
        """The newest setpoint that has reached the controller by `now`."""
        queue = self._queue
        while queue and queue[0][0] <= now:
            self.current = queue.popleft()[1]
        return self.current


def _finite(x: float) -> float:
    return x if x == x else 0.0  # x == x: not NaN


class Multicopter:
    """Position, velocity, attitude and controller state of one vehicle, stepped by `step`."""

    def __init__(self, yaw: float = 0.0, airframe: Airframe = Airframe(), rng: random.Random | None = None) -> None:
        """`rng` drives the airframe's wander; without one the vehicle flies the mean (deterministic) model."""
        self.airframe = airframe
        self._rng = rng
        self._wander = [0.0, 0.0, 0.0]  # m/s^2, the random push now
        self.pos = [0.0, 0.0, 0.0]
        self.vel = [0.0, 0.0, 0.0]
        self.acc = [0.0, 0.0, 0.0]  # what the vehicle accelerates at now (NED, gravity included)
        self.thrust = [0.0, 0.0, -GRAVITY]  # specific thrust it produces now (NED, m/s^2)
        self.vel_int = [0.0, 0.0, 0.0]  # the velocity PID's integral (m/s^2)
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

    def reset_controller(self) -> None:
        """Motors off: the integrator and the thrust start over, as PX4 does at arming."""
        self.vel_int = [0.0, 0.0, 0.0]
        self.thrust = [0.0, 0.0, 0.0]

    def step(self, dt: float, target: Target | None, params: ControlParams) -> None:
        """Advance `dt` seconds flying to `target`; None means motors off."""
        if dt <= 0.0:
            return
        vel, pos = self.vel, self.pos
        if target is None:
            if self.on_ground and vel == [0.0, 0.0, 0.0]:
                return
            self.thrust = [0.0, 0.0, 0.0]
            acc = [-FALL_DRAG * vel[0], -FALL_DRAG * vel[1], GRAVITY]
        else:
            command = self._control(dt, target, params)
            k = min(1.0, dt / self.airframe.tau)
            thrust = self.thrust
            drag = self.airframe.drag
            for i in range(3):
                thrust[i] += (command[i] - thrust[i]) * k
            w = self._push(dt)
            acc = [thrust[0] - drag * vel[0] + w[0], thrust[1] - drag * vel[1] + w[1],
                   thrust[2] + GRAVITY - drag * vel[2] + w[2]]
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
        self._attitude(dt, target, params)

    def _push(self, dt: float) -> list[float]:
        """The wander: a first-order (Ornstein-Uhlenbeck) random acceleration, zero without an rng."""
        af, w = self.airframe, self._wander
        if self._rng is None or af.wander_tau <= 0.0:
            return w
        a = math.exp(-dt / af.wander_tau)
        b = math.sqrt(1.0 - a * a)
        gauss = self._rng.gauss
        for i, sigma in enumerate((af.wander_xy, af.wander_xy, af.wander_z)):
            w[i] = a * w[i] + b * sigma * gauss(0.0, 1.0)
        return w

    def _control(self, dt: float, t: Target, p: ControlParams) -> list[float]:
        """PX4's PositionControl: the specific thrust (NED, m/s^2) it commands now."""
        pos, vel = self.pos, self.vel
        (px, py, pz), (vx, vy, vz), (ax, ay, az) = t.position, t.velocity, t.acceleration
        # position P: its part wins over the feed-forward at the horizontal speed cap
        ex = px - pos[0] if px == px else 0.0
        ey = py - pos[1] if py == py else 0.0
        ez = pz - pos[2] if pz == pz else 0.0
        gain_xy, gain_z = p.xy_p, p.z_p
        if t.smooth:
            e_xy = math.hypot(ex, ey)
            if e_xy > 0.0:
                gain_xy = min(gain_xy, math.sqrt(2.0 * BRAKE_MARGIN * p.smooth_acc / e_xy))
            if ez != 0.0:
                brake = p.smooth_up_acc if ez > 0.0 else p.smooth_down_acc  # stopping a descent takes thrust
                gain_z = min(gain_z, math.sqrt(2.0 * BRAKE_MARGIN * brake / abs(ez)))
        pxv, pyv, pzv = gain_xy * ex, gain_xy * ey, gain_z * ez
        fx, fy = _finite(vx), _finite(vy)
        sx, sy = _constrain_xy(pxv, pyv, fx, fy, p.xy_speed)
        # an axis with neither position nor velocity is not velocity-controlled
        vel_x = sx if (px == px or vx == vx) else NAN
        vel_y = sy if (py == py or vy == vy) else NAN
        vel_z = min(max(pzv + _finite(vz), -p.up_speed), p.down_speed) if (pz == pz or vz == vz) else NAN
        # velocity PID (D on the measured acceleration) plus the acceleration feed-forward
        acc, vint = self.acc, self.vel_int
        gains = ((p.xy_vel_p, p.xy_vel_i, p.xy_vel_d),) * 2 + ((p.z_vel_p, p.z_vel_i, p.z_vel_d),)
        err = [0.0, 0.0, 0.0]
        acc_sp = [0.0, 0.0, 0.0]
        for i, (vs, ff) in enumerate(((vel_x, ax), (vel_y, ay), (vel_z, az))):
            kp, _, kd = gains[i]
            if vs == vs:
                err[i] = vs - vel[i]
                acc_sp[i] = kp * err[i] + vint[i] - kd * acc[i] + _finite(ff)
            else:
                acc_sp[i] = _finite(ff)
        thr = _thrust(acc_sp, p)
        # anti-windup: vertical stops integrating in saturation, horizontal tracks the saturation
        if (thr[2] >= -p.thr_min and err[2] >= 0.0) or (thr[2] <= -p.thr_max and err[2] <= 0.0):
            err[2] = 0.0
        scale = GRAVITY / p.thr_hover
        arw = 2.0 / p.xy_vel_p
        err[0] -= arw * (acc_sp[0] - thr[0] * scale)
        err[1] -= arw * (acc_sp[1] - thr[1] * scale)
        for i in range(3):
            vint[i] += err[i] * gains[i][1] * dt
        vint[2] = min(max(vint[2], -GRAVITY), GRAVITY)
        return [thr[0] * scale, thr[1] * scale, thr[2] * scale]

    def _attitude(self, dt: float, target: Target | None, p: ControlParams) -> None:
        roll0, pitch0, yaw0 = self.roll, self.pitch, self.yaw
        if target is not None and target.yaw == target.yaw:
            err = math.remainder(target.yaw - self.yaw, math.tau)
            step = p.yaw_rate * dt
            self.yaw = math.remainder(self.yaw + max(-step, min(step, err)), math.tau)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        tx, ty, tz = self.thrust
        up = max(-tz, 1e-6)
        forward = tx * c + ty * s
        right = -tx * s + ty * c
        self.pitch = -math.atan2(forward, up)
        self.roll = math.atan2(right, up)
        self.rates = ((self.roll - roll0) / dt, (self.pitch - pitch0) / dt,
                      math.remainder(self.yaw - yaw0, math.tau) / dt)

    def quaternion(self) -> tuple[float, float, float, float]:
        """Attitude as (w, x, y, z), body FRD to local NED, from ZYX Euler angles."""
        cr, sr = math.cos(self.roll / 2), math.sin(self.roll / 2)
        cp, sp = math.cos(self.pitch / 2), math.sin(self.pitch / 2)
        cy, sy = math.cos(self.yaw / 2), math.sin(self.yaw / 2)
        return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def _constrain_xy(px: float, py: float, fx: float, fy: float, limit: float) -> tuple[float, float]:
    """PX4's ControlMath::constrainXY: the sum v0 + v1 capped at `limit`, v0 (position part) first."""
    sx, sy = px + fx, py + fy
    if math.hypot(sx, sy) <= limit:
        return sx, sy
    n0 = math.hypot(px, py)
    if n0 >= limit:
        return px * limit / n0, py * limit / n0
    n1 = math.hypot(fx, fy)
    if n1 < 1e-9:
        return px, py
    # largest s in [0, 1] with |v0 + s v1| = limit
    ux, uy = fx / n1, fy / n1
    b = px * ux + py * uy
    s = -b + math.sqrt(max(b * b - (n0 * n0 - limit * limit), 0.0))
    return px + s * ux, py + s * uy


def _thrust(acc_sp: list[float], p: ControlParams) -> list[float]:
    """PX4's acceleration control and thrust saturation: normalised thrust vector (NED) for `acc_sp`."""
    ax, ay, az = acc_sp
    # body z from the horizontal acceleration and gravity, tilt-limited
    bx, by, bz = -ax, -ay, GRAVITY
    norm = math.sqrt(bx * bx + by * by + bz * bz)
    bx, by, bz = bx / norm, by / norm, bz / norm
    tilt = math.acos(min(1.0, bz))
    if tilt > p.tilt_max:
        h = math.hypot(bx, by)
        bx, by, bz = bx / h * math.sin(p.tilt_max), by / h * math.sin(p.tilt_max), math.cos(p.tilt_max)
    collective = (az * (p.thr_hover / GRAVITY) - p.thr_hover) / bz
    collective = min(collective, -p.thr_min)
    tx, ty, tz = bx * collective, by * collective, bz * collective
    # vertical first, keeping a horizontal margin; then what is left for horizontal thrust
    xy = math.hypot(tx, ty)
    if xy > 1e-9:
        margin = min(xy, p.thr_xy_marg)
        tz = max(tz, -math.sqrt(p.thr_max * p.thr_max - margin * margin))
    tz = min(max(tz, -p.thr_max), -p.thr_min)
    xy_max = math.sqrt(max(p.thr_max * p.thr_max - tz * tz, 0.0))
    if xy > xy_max:
        tx, ty = tx * xy_max / xy, ty * xy_max / xy
    return [tx, ty, tz]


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
