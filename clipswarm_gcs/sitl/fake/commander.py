"""What PX4's commander, navigator and land detector decide for one vehicle.

MAVLink-free on purpose: `Commander` takes requests (arm, mode, takeoff,
setpoints) with the time they happened and answers with a MAV_RESULT, and
`update(now)` moves the vehicle, runs the failsafes and the auto-disarm.
Tests drive it with explicit times; `autopilot.py` wires it to MAVLink.

PX4 behaviour it follows (Commander.cpp, UserModeIntention.cpp, failsafe.cpp):
- While disarmed any mode switch is accepted; arming then runs the checks of
  the selected mode (offboard needs a setpoint stream faster than 2 Hz,
  position modes need GPS, stick modes need RC, which the fake lacks).
- While armed a mode switch is accepted only if the mode can run now.
- Refused arming and mode switches answer TEMPORARILY_REJECTED (MAVSDK:
  COMMAND_DENIED); disarming in the air without force is refused the same way.
- Takeoff climbs to MIS_TAKEOFF_ALT above home and then holds; landing
  descends, touches down, and disarms COM_DISARM_LAND later; a vehicle armed
  that never leaves the ground disarms after COM_DISARM_PRFLT.
- Offboard setpoints older than COM_OF_LOSS_T are a loss: COM_OBL_RC_ACT picks
  position mode (holds; the default), hold, or land/return after holding for
  COM_FAIL_ACT_T. The failsafe mode stays until the ground station picks
  another (the fake does not drop back into offboard by itself).
- No ground station heartbeat for COM_DL_LOSS_T, once one was heard, is a
  link loss: NAV_DLL_ACT picks nothing (the default), hold, or land/return
  after holding for COM_FAIL_ACT_T; PX4 ignores it while landing.
- GPS lost in flight: land. Battery below BAT_CRIT_THR: no arming, and
  COM_LOW_BAT_ACT decides what happens in flight.
Home is set where the vehicle arms, in the local frame whose origin is where
it booted (as PX4's estimator origin).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, replace
from enum import Enum

from pymavlink.dialects.v20 import common as mavlink

from clipswarm_gcs.px4 import (OFFBOARD_MIN_RATE_HZ, DataLinkLossAction, FlightMode, LowBatteryAction,
                               OffboardLossAction)
from clipswarm_gcs.sitl.fake.dynamics import Airframe, Battery, ControlParams, DelayLine, Multicopter, Target
from clipswarm_gcs.sitl.fake.faults import Faults
from clipswarm_gcs.sitl.fake.params import ParamStore

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED

ON_GROUND = mavlink.MAV_LANDED_STATE_ON_GROUND
IN_AIR = mavlink.MAV_LANDED_STATE_IN_AIR
TAKING_OFF = mavlink.MAV_LANDED_STATE_TAKEOFF
LANDING = mavlink.MAV_LANDED_STATE_LANDING

STICK_MODES = frozenset({FlightMode.MANUAL, FlightMode.ALTCTL, FlightMode.STABILIZED, FlightMode.ACRO})
"""Modes that fly from RC sticks; the fake has no RC. (Position mode with centred sticks holds.)"""
PREVENTS_ARMING = frozenset({FlightMode.LAND, FlightMode.RETURN})
"""PX4 will not arm in these; after disarming it returns to the last mode that allows arming."""
MAX_STEP_S = 0.02
MAX_SUBSTEPS = 4  # a stalled caller gets coarser steps, not a pile of work that stalls it more
AIRBORNE_HEIGHT_M = 0.2
TAKEOFF_DONE_M = 0.1
OFFBOARD_LOSS_MODES: dict[int, FlightMode | None] = {
    OffboardLossAction.TERMINATE: None, OffboardLossAction.DISARM: None, OffboardLossAction.LAND: FlightMode.LAND,
    OffboardLossAction.RETURN: FlightMode.RETURN, OffboardLossAction.HOLD: FlightMode.HOLD}
"""COM_OBL_RC_ACT's values as the mode PX4 takes (None: motors off); the others fall back to position mode."""
DATALINK_LOSS_MODES: dict[int, FlightMode | None] = {
    DataLinkLossAction.TERMINATE: None, DataLinkLossAction.DISARM: None, DataLinkLossAction.LAND: FlightMode.LAND,
    DataLinkLossAction.RETURN: FlightMode.RETURN, DataLinkLossAction.HOLD: FlightMode.HOLD}
"""NAV_DLL_ACT's values as the mode PX4 takes (None: motors off)."""
BATTERY_WARN_LEVELS = ((mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY, "BAT_EMERGEN_THR", "Emergency battery level"),
                       (mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL, "BAT_CRIT_THR", "Critical battery"),
                       (mavlink.MAV_BATTERY_CHARGE_STATE_LOW, "BAT_LOW_THR", "Low battery"))


class ReturnPhase(Enum):
    CLIMB = 1
    CRUISE = 2
    DESCEND = 3


@dataclass(frozen=True)
class Event:
    """A line PX4 would put in a STATUSTEXT."""

    severity: int
    text: str


class Commander:
    """Arming, flight modes, failsafes and motion of one simulated PX4 multicopter."""

    def __init__(self, params: ParamStore, faults: Faults, now: float, airframe: Airframe = Airframe(),
                 rng: random.Random | None = None) -> None:
        """`rng` (seeded) sets the heading its landings drift to, and with `faults.wander` drives its wander."""
        self.params = params
        self.faults = faults
        self.body = Multicopter(airframe=airframe, rng=rng if faults.wander else None)
        self.battery = Battery(faults.battery_pct / 100.0, cells=params.int("BAT1_N_CELLS"))
        self.armed = False
        self.mode = FlightMode.HOLD
        self.mode_after_disarm = FlightMode.HOLD
        self.airborne = False
        self.ever_airborne = False
        self.failsafe = False
        self.home = (0.0, 0.0, 0.0)
        self.home_yaw = 0.0
        self.home_version = 0  # bumps when home moves, so telemetry can announce it
        self.events: list[Event] = []
        self.battery_warning = mavlink.MAV_BATTERY_CHARGE_STATE_OK
        self._last_update = now
        self._armed_at = now
        self._touchdown_at = now
        self._hold = (0.0, 0.0, 0.0)
        self._takeoff_z = 0.0
        self._takeoff_height: float | None = None
        self._takeoffs_ignored = 0  # take-off commands left undone so far (`Faults.ignore_takeoffs`)
        self._return_phase = ReturnPhase.CLIMB
        self._return_z = 0.0
        self._pending: tuple[float, FlightMode] | None = None  # failsafe mode and when it acts
        self._setpoints = DelayLine(airframe.latency)  # offboard setpoints, as they reach the controller
        heading = rng.uniform(0.0, math.tau) if rng is not None else 0.0
        drift = airframe.land_drift if rng is not None else 0.0
        self._drift = (drift * math.cos(heading), drift * math.sin(heading))
        self._descent_from = now  # when the current auto descent began (its drift counts from then)
        self._setpoint_t: tuple[float, float] | None = None  # arrival of the last two valid setpoints
        self._gcs_heard: float | None = None  # the last ground station heartbeat; None: none yet
        self._gcs_lost = False
        self._gps_was_ok = True
        self._limits_version = -1
        self._limits = ControlParams()
        self._update_battery_warning(announce=False)

    # --- what telemetry reports ---

    @property
    def landed_state(self) -> int:
        if not self.airborne:
            return ON_GROUND
        if self.mode is FlightMode.TAKEOFF:
            return TAKING_OFF
        if self.mode is FlightMode.LAND or (
                self.mode is FlightMode.RETURN and self._return_phase is ReturnPhase.DESCEND):
            return LANDING
        return IN_AIR

    def gps_ok(self, now: float) -> bool:
        return self.faults.gps_ok(now)

    def offboard_signal(self, now: float) -> bool:
        """Setpoints arriving faster than 2 Hz, the last one recent."""
        if self._setpoint_t is None:
            return False
        prev, last = self._setpoint_t
        period = 1.0 / OFFBOARD_MIN_RATE_HZ
        return now - last < period and last - prev < period

    def arming_denial(self, now: float) -> str | None:
        """Why arming would be refused now (None: it would be accepted)."""
        if self.faults.refuse_arming:
            return "Preflight Fail: injected arming fault"
        if self.battery_warning >= mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL:
            return "Arming denied: critical battery"
        if self.mode in PREVENTS_ARMING:
            return f"Arming denied: not possible in {self.mode.name.lower()} mode"
        reason = self._cannot_run(self.mode, now)
        return None if reason is None else f"Arming denied: {reason}"

    # --- requests (each returns a MAV_RESULT) ---

    def arm(self, now: float) -> int:
        if self.armed:
            return ACCEPTED
        denial = self.arming_denial(now)
        if denial is not None:
            self._event(mavlink.MAV_SEVERITY_CRITICAL, denial)
            return REJECTED
        self.armed = True
        self.failsafe = False
        self.ever_airborne = False
        self._armed_at = now
        self.home = tuple(self.body.pos)
        self.home_yaw = self.body.yaw
        self.home_version += 1
        self._hold = self.home
        self.body.reset_controller()
        if self.mode is FlightMode.TAKEOFF:
            self._start_takeoff()
        self._event(mavlink.MAV_SEVERITY_INFO, "Armed by external command")
        return ACCEPTED

    def disarm(self, now: float, forced: bool = False) -> int:
        if not self.armed:
            return ACCEPTED
        if self.airborne and not forced:
            self._event(mavlink.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return REJECTED
        self._disarm("Disarmed by external command")
        return ACCEPTED

    def set_mode(self, mode: FlightMode, now: float) -> int:
        if mode is FlightMode.OFFBOARD and self.faults.refuse_offboard:
            self._event(mavlink.MAV_SEVERITY_CRITICAL, "Switching to offboard is currently not available")
            return REJECTED
        if self.armed:
            reason = self._cannot_run(mode, now)
            if reason is not None:
                self._event(mavlink.MAV_SEVERITY_CRITICAL, f"Switching to {mode.name.lower()} rejected: {reason}")
                return REJECTED
        self._enter(mode)
        self.failsafe = False
        self._pending = None
        return ACCEPTED

    def takeoff(self, now: float, height_m: float | None = None) -> int:
        """Take off to `height_m` above home (None: MIS_TAKEOFF_ALT, which is also the least PX4 climbs)."""
        if self._takeoffs_ignored < self.faults.ignore_takeoffs:
            self._takeoffs_ignored += 1
            return ACCEPTED
        floor = self.params["MIS_TAKEOFF_ALT"]
        if height_m is not None and height_m < floor - 0.1:
            self._event(mavlink.MAV_SEVERITY_CRITICAL, f"Using minimum takeoff altitude: {floor:.2f} m")
        self._takeoff_height = None if height_m is None else max(height_m, floor)
        return self.set_mode(FlightMode.TAKEOFF, now)

    @property
    def last_setpoint(self) -> Target | None:
        """The newest offboard setpoint received (the controller acts on it `Airframe.latency` later)."""
        return self._setpoints.newest

    def gcs_heartbeat(self, now: float) -> None:
        """A ground station's heartbeat arrived (its link is up)."""
        self._gcs_heard = now
        if self._gcs_lost:
            self._gcs_lost = False
            self._event(mavlink.MAV_SEVERITY_INFO, "Connection to ground station regained")

    def setpoint(self, target: Target, now: float) -> None:
        """A valid offboard setpoint arrived."""
        self._setpoints.push(target, now)
        self._setpoint_t = (now if self._setpoint_t is None else self._setpoint_t[1], now)

    # --- time ---

    def update(self, now: float) -> None:
        dt = now - self._last_update
        if dt <= 0.0:
            return
        self._last_update = now
        self._check_gps(now)
        self._check_offboard(now)
        self._check_datalink(now)
        if self._pending is not None and now >= self._pending[0]:
            self._enter(self._pending[1])
            self._pending = None
        limits = self._current_limits()
        steps = min(MAX_SUBSTEPS, max(1, math.ceil(dt / MAX_STEP_S)))
        for k in range(steps):
            self.body.step(dt / steps, self._target(now - dt + (k + 1) * dt / steps), limits)
            self._advance_mode()
        self.battery.step(dt, self.armed)
        self._update_battery_warning(announce=True)
        self._land_detector(now)

    # --- internals ---

    def _cannot_run(self, mode: FlightMode, now: float) -> str | None:
        if mode in STICK_MODES:
            return "no manual control input"
        if mode is FlightMode.MISSION:
            return "no valid mission"
        if not self.gps_ok(now):
            return "no global position"
        if mode is FlightMode.OFFBOARD and not self.offboard_signal(now):
            return "no offboard signal"
        return None

    def _enter(self, mode: FlightMode) -> None:
        self.mode = mode
        if mode not in PREVENTS_ARMING:
            self.mode_after_disarm = mode
        self._hold = tuple(self.body.pos)
        if mode is FlightMode.TAKEOFF:
            self._start_takeoff()
        elif mode is FlightMode.LAND:
            self._descent_from = self._last_update
        elif mode is FlightMode.RETURN:
            self._return_phase = ReturnPhase.CLIMB
            self._return_z = min(self.body.pos[2], self.home[2] - self.params["RTL_RETURN_ALT"])

    def _start_takeoff(self) -> None:
        base = self.home[2] if self.armed else self.body.pos[2]
        height = self.params["MIS_TAKEOFF_ALT"] if self._takeoff_height is None else self._takeoff_height
        self._takeoff_z = base - height

    def _disarm(self, why: str) -> None:
        self.armed = False
        self._pending = None
        if self.mode in PREVENTS_ARMING:
            self.mode = self.mode_after_disarm
        self._event(mavlink.MAV_SEVERITY_INFO, why)

    def _event(self, severity: int, text: str) -> None:
        self.events.append(Event(severity, text))

    def _failsafe(self, reason: str, mode: FlightMode, now: float, delay: bool) -> None:
        """Take over: hold first when `delay` (COM_FAIL_ACT_T), then fly `mode`."""
        self.failsafe = True
        self._event(mavlink.MAV_SEVERITY_CRITICAL, f"Failsafe activated: {reason}")
        hold_s = self.params["COM_FAIL_ACT_T"] if delay else 0.0
        if hold_s > 0.0:
            self._enter(FlightMode.HOLD)
            self._pending = (now + hold_s, mode)
        else:
            self._enter(mode)
            self._pending = None

    def _check_offboard(self, now: float) -> None:
        if not self.armed or self.mode is not FlightMode.OFFBOARD:
            return
        last = self._setpoint_t[1] if self._setpoint_t is not None else -math.inf
        if now - last <= self.params["COM_OF_LOSS_T"]:
            return
        action = self.params.int("COM_OBL_RC_ACT")
        # position (the default); altitude and manual fall back to it without RC
        self._lost_signal("offboard signal lost", OFFBOARD_LOSS_MODES.get(action, FlightMode.POSCTL), now)

    def _check_datalink(self, now: float) -> None:
        if self._gcs_lost or self._gcs_heard is None or now - self._gcs_heard <= self.params.int("COM_DL_LOSS_T"):
            return
        self._gcs_lost = True
        self._event(mavlink.MAV_SEVERITY_CRITICAL, "Connection to ground station lost")
        action = self.params.int("NAV_DLL_ACT")
        landing = self.mode is FlightMode.LAND or (self._pending is not None and self._pending[1] is FlightMode.LAND)
        if not self.armed or landing or action == DataLinkLossAction.DISABLED:
            return
        self._lost_signal("no connection to ground station", DATALINK_LOSS_MODES.get(action, FlightMode.HOLD), now)

    def _lost_signal(self, reason: str, mode: FlightMode | None, now: float) -> None:
        """PX4's answer to a lost signal: motors off (None), or a mode (Land and Return after COM_FAIL_ACT_T in Hold)."""
        if mode is None:
            self._event(mavlink.MAV_SEVERITY_EMERGENCY, f"Failsafe activated: {reason}, motors off")
            self._disarm("Disarmed by failsafe")
        else:
            self._failsafe(reason, mode, now, delay=mode in (FlightMode.LAND, FlightMode.RETURN))

    def _check_gps(self, now: float) -> None:
        ok = self.gps_ok(now)
        if ok == self._gps_was_ok:
            return
        self._gps_was_ok = ok
        if ok:
            self._event(mavlink.MAV_SEVERITY_INFO, "GPS fix regained")
            return
        self._event(mavlink.MAV_SEVERITY_CRITICAL, "GPS fix lost")
        if self.armed and self.airborne and self.mode is not FlightMode.LAND:
            self._failsafe("no global position", FlightMode.LAND, now, delay=False)

    def _update_battery_warning(self, announce: bool) -> None:
        level = mavlink.MAV_BATTERY_CHARGE_STATE_OK
        text = ""
        for state, param, message in BATTERY_WARN_LEVELS:
            if self.battery.remaining < self.params[param]:
                level, text = state, message
                break
        if level <= self.battery_warning and self.armed:
            return  # armed, PX4 only lets the warning grow
        rising = level > self.battery_warning
        self.battery_warning = level
        if not (announce and rising):
            return
        self._event(mavlink.MAV_SEVERITY_EMERGENCY, text)
        action = self.params.int("COM_LOW_BAT_ACT")
        if not (self.armed and self.airborne) or action == LowBatteryAction.WARNING:
            return
        critical = level >= mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL
        emergency = level >= mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY
        if action == LowBatteryAction.LAND and critical and self.mode is not FlightMode.LAND:
            self._failsafe(text.lower(), FlightMode.LAND, self._last_update, delay=False)
        elif action == LowBatteryAction.RETURN_OR_LAND and emergency and self.mode is not FlightMode.LAND:
            self._failsafe(text.lower(), FlightMode.LAND, self._last_update, delay=False)
        elif action == LowBatteryAction.RETURN_OR_LAND and critical and self.mode is not FlightMode.RETURN:
            self._failsafe(text.lower(), FlightMode.RETURN, self._last_update, delay=False)

    def _current_limits(self) -> ControlParams:
        p = self.params
        if p.version != self._limits_version:
            self._limits_version = p.version
            self._limits = ControlParams(
                xy_p=p["MPC_XY_P"], z_p=p["MPC_Z_P"], xy_vel_p=p["MPC_XY_VEL_P_ACC"],
                xy_vel_i=p["MPC_XY_VEL_I_ACC"], xy_vel_d=p["MPC_XY_VEL_D_ACC"], z_vel_p=p["MPC_Z_VEL_P_ACC"],
                z_vel_i=p["MPC_Z_VEL_I_ACC"], z_vel_d=p["MPC_Z_VEL_D_ACC"],
                xy_speed=p["MPC_XY_VEL_MAX"], up_speed=p["MPC_Z_VEL_MAX_UP"], down_speed=p["MPC_Z_VEL_MAX_DN"],
                tilt_max=math.radians(p["MPC_TILTMAX_AIR"]), thr_hover=p["MPC_THR_HOVER"],
                thr_min=p["MPC_THR_MIN"], thr_max=p["MPC_THR_MAX"], thr_xy_marg=p["MPC_THR_XY_MARG"],
                smooth_acc=p["MPC_ACC_HOR"], smooth_up_acc=p["MPC_ACC_UP_MAX"],
                smooth_down_acc=p["MPC_ACC_DOWN_MAX"], yaw_rate=math.radians(p["MPC_YAWRAUTO_MAX"]))
        lim = self._limits
        mode = self.mode
        if mode is FlightMode.TAKEOFF:
            return replace(lim, up_speed=min(lim.up_speed, p["MPC_TKO_SPEED"]))
        if mode is FlightMode.RETURN and self._return_phase is ReturnPhase.CRUISE:
            return replace(lim, xy_speed=min(lim.xy_speed, p["MPC_XY_CRUISE"]))
        return lim

    def _target(self, now: float) -> Target | None:
        """What the position controller tracks at `now`; None: motors off."""
        if not self.armed:
            return None
        mode, pos = self.mode, self.body.pos
        if mode is FlightMode.OFFBOARD:
            return self._setpoints.at(now) or Target.hold(self._hold)
        if mode is FlightMode.TAKEOFF:
            return Target.hold((self._hold[0], self._hold[1], self._takeoff_z))
        if not self.airborne:
            return Target.hold((pos[0], pos[1], 0.0))  # armed on the ground: idle
        if mode is FlightMode.LAND:
            return self._descend(self._hold)
        if mode is FlightMode.RETURN:
            if self._return_phase is ReturnPhase.CLIMB:
                return Target.hold((self._hold[0], self._hold[1], self._return_z))
            if self._return_phase is ReturnPhase.CRUISE:
                return Target.hold((self.home[0], self.home[1], self._return_z), yaw=self.home_yaw)
            return self._descend(self.home)
        return Target.hold(self._hold)

    def _descend(self, over: tuple[float, float, float]) -> Target:
        """PX4's landing: MPC_Z_V_AUTO_DN high up, slowing from MPC_LAND_ALT1 to MPC_LAND_SPEED at
        MPC_LAND_ALT2, over a point that drifts slowly sideways (as PX4 SITL's landings did)."""
        p, height = self.params, self.body.height
        fast, slow = p["MPC_Z_V_AUTO_DN"], p["MPC_LAND_SPEED"]
        alt1, alt2 = p["MPC_LAND_ALT1"], p["MPC_LAND_ALT2"]
        u = min(max((height - alt2) / max(alt1 - alt2, 1e-6), 0.0), 1.0)
        speed = slow + u * max(fast - slow, 0.0)
        drifted = self._last_update - self._descent_from
        return Target(position=(over[0] + self._drift[0] * drifted, over[1] + self._drift[1] * drifted, math.nan),
                      velocity=(math.nan, math.nan, speed))

    def _advance_mode(self) -> None:
        pos = self.body.pos
        if self.mode is FlightMode.TAKEOFF and self.armed and abs(pos[2] - self._takeoff_z) < TAKEOFF_DONE_M:
            self.mode = self.mode_after_disarm = FlightMode.HOLD  # navigator loiters after takeoff
            self._hold = (self._hold[0], self._hold[1], self._takeoff_z)
        elif self.mode is FlightMode.RETURN and self.armed:
            if self._return_phase is ReturnPhase.CLIMB and pos[2] - self._return_z < TAKEOFF_DONE_M:
                self._return_phase = ReturnPhase.CRUISE
            elif self._return_phase is ReturnPhase.CRUISE and \
                    math.hypot(pos[0] - self.home[0], pos[1] - self.home[1]) < 0.3:
                self._return_phase = ReturnPhase.DESCEND
                self._descent_from = self._last_update

    def _land_detector(self, now: float) -> None:
        body = self.body
        if not self.airborne:
            if self.armed and body.height > AIRBORNE_HEIGHT_M:
                self.airborne = self.ever_airborne = True
            elif self.armed:
                waited = now - (self._touchdown_at if self.ever_airborne else self._armed_at)
                limit = self.params["COM_DISARM_LAND" if self.ever_airborne else "COM_DISARM_PRFLT"]
                if limit > 0 and waited >= limit:
                    self._disarm("Disarmed by auto disarm")
            return
        if body.on_ground and body.vel[2] >= 0.0:
            self.airborne = False
            self._touchdown_at = now
            if not self.armed:
                self.ever_airborne = False
            self._event(mavlink.MAV_SEVERITY_INFO, "Landing detected")
