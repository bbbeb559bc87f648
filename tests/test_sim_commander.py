"""PX4's arming, mode and failsafe logic in the fake, driven with explicit times (no network)."""

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink

from clipswarm_gcs.px4 import DataLinkLossAction, FlightMode, LowBatteryAction, OffboardLossAction
from clipswarm_gcs.sitl.fake.commander import ACCEPTED, IN_AIR, LANDING, ON_GROUND, REJECTED, TAKING_OFF, Commander
from clipswarm_gcs.sitl.fake.dynamics import NAN, Target
from clipswarm_gcs.sitl.fake.faults import Faults
from clipswarm_gcs.sitl.fake.params import ParamStore

pytestmark = pytest.mark.timeout(30)

FAST = {"MIS_TAKEOFF_ALT": 5.0, "MPC_TKO_SPEED": 3.0, "MPC_LAND_SPEED": 2.0, "MPC_Z_VEL_MAX_DN": 3.0}


class Sim:
    """A commander and its clock, stepped at 100 Hz."""

    def __init__(self, faults: Faults = Faults(), **params: float) -> None:
        self.t = 0.0
        self.c = Commander(ParamStore({**FAST, **params}), faults, self.t)

    def run(self, seconds: float, setpoint: Target | None = None, rate_hz: float = 20.0) -> None:
        next_sp = self.t
        for _ in range(round(seconds / 0.01)):
            self.t = round(self.t + 0.01, 6)
            if setpoint is not None and self.t >= next_sp:
                self.c.setpoint(setpoint, self.t)
                next_sp += 1.0 / rate_hz
            self.c.update(self.t)

    def until(self, condition, timeout: float, setpoint: Target | None = None) -> float:
        start = self.t
        while not condition():
            assert self.t - start < timeout, f"not reached in {timeout} s"
            self.run(0.1, setpoint)
        return self.t - start

    def texts(self) -> list[str]:
        return [e.text for e in self.c.events]

    def airborne(self, setpoint: Target | None = None) -> None:
        assert self.c.arm(self.t) == ACCEPTED
        assert self.c.takeoff(self.t) == ACCEPTED
        self.until(lambda: self.c.mode is FlightMode.HOLD, 10)


def test_takeoff_climbs_to_takeoff_altitude_then_holds():
    sim = Sim()
    states = set()
    assert sim.c.arm(sim.t) == ACCEPTED and sim.c.takeoff(sim.t) == ACCEPTED
    while sim.c.mode is FlightMode.TAKEOFF:
        sim.run(0.05)
        states.add(sim.c.landed_state)
        assert sim.t < 10
    assert TAKING_OFF in states
    sim.run(2.0)
    assert sim.c.landed_state == IN_AIR
    assert sim.c.body.height == pytest.approx(5.0, abs=0.1)


def test_land_touches_down_reports_on_ground_and_disarms_after_com_disarm_land():
    sim = Sim()
    sim.airborne()
    assert sim.c.set_mode(FlightMode.LAND, sim.t) == ACCEPTED
    sim.run(0.5)
    assert sim.c.landed_state == LANDING
    sim.until(lambda: sim.c.landed_state == ON_GROUND, 10)
    assert sim.c.body.on_ground and sim.c.armed
    sim.run(1.0)
    assert sim.c.armed  # PX4 does not disarm in the first second after touchdown
    sim.run(1.1)
    assert not sim.c.armed and "Disarmed by auto disarm" in sim.texts()
    assert sim.c.mode is FlightMode.HOLD  # back to the last mode that allows arming


def test_armed_without_taking_off_disarms_after_com_disarm_prflt():
    sim = Sim(COM_DISARM_PRFLT=3.0)
    assert sim.c.arm(sim.t) == ACCEPTED
    sim.run(2.9)
    assert sim.c.armed
    sim.run(0.2)
    assert not sim.c.armed


def test_disarm_in_air_is_refused_but_forced_disarm_kills_and_the_vehicle_falls():
    sim = Sim()
    sim.airborne()
    assert sim.c.disarm(sim.t) == REJECTED and sim.c.armed
    assert sim.c.disarm(sim.t, forced=True) == ACCEPTED
    sim.run(1.5)
    assert not sim.c.armed and sim.c.body.on_ground


def test_offboard_switch_on_the_ground_is_accepted_but_arming_needs_setpoints_faster_than_2hz():
    sim = Sim()
    assert sim.c.set_mode(FlightMode.OFFBOARD, sim.t) == ACCEPTED  # disarmed: any mode
    assert sim.c.arm(sim.t) == REJECTED
    assert "Arming denied: no offboard signal" in sim.texts()[-1]
    ground = Target.hold((0.0, 0.0, 0.0))
    sim.run(2.0, ground, rate_hz=1.5)  # too slow
    assert sim.c.arm(sim.t) == REJECTED
    sim.run(1.0, ground, rate_hz=5.0)
    assert sim.c.arm(sim.t) == ACCEPTED


def test_switching_into_offboard_in_flight_needs_the_stream():
    sim = Sim()
    sim.airborne()
    assert sim.c.set_mode(FlightMode.OFFBOARD, sim.t) == REJECTED
    target = Target.hold((4.0, -3.0, -6.0))
    sim.run(0.5, target)
    assert sim.c.set_mode(FlightMode.OFFBOARD, sim.t) == ACCEPTED
    sim.run(15.0, target)
    assert math.dist(sim.c.body.pos, (4.0, -3.0, -6.0)) < 0.1


def test_offboard_velocity_setpoints_move_the_vehicle():
    sim = Sim()
    sim.airborne()
    sp = Target(velocity=(1.0, 0.0, 0.0), position=(NAN, NAN, -5.0))
    sim.run(0.5, sp)
    assert sim.c.set_mode(FlightMode.OFFBOARD, sim.t) == ACCEPTED
    x0 = sim.c.body.pos[0]
    sim.run(8.0, sp)  # the velocity integral takes a few seconds to carry the drag
    assert sim.c.body.pos[0] - x0 == pytest.approx(6.5, abs=1.0)
    assert sim.c.body.vel[0] == pytest.approx(1.0, abs=0.15)


def _in_offboard(sim: Sim, target: Target) -> None:
    sim.airborne()
    sim.run(0.5, target)
    assert sim.c.set_mode(FlightMode.OFFBOARD, sim.t) == ACCEPTED
    sim.run(3.0, target)


def test_offboard_loss_default_switches_to_position_mode_and_holds():
    sim = Sim()
    target = Target.hold((2.0, 2.0, -5.0))
    _in_offboard(sim, target)
    sim.run(0.9)  # setpoints stop; COM_OF_LOSS_T is 1 s
    assert sim.c.mode is FlightMode.OFFBOARD
    sim.run(0.2)
    assert sim.c.mode is FlightMode.POSCTL and sim.c.failsafe
    where = tuple(sim.c.body.pos)
    sim.run(5.0)
    assert math.dist(where, sim.c.body.pos) < 0.3 and sim.c.armed and sim.c.airborne
    sim.run(1.0, target)  # setpoints back: the failsafe mode stays until the GCS picks one
    assert sim.c.mode is FlightMode.POSCTL


def test_offboard_loss_with_land_action_holds_first_then_lands():
    sim = Sim(COM_OBL_RC_ACT=OffboardLossAction.LAND, COM_FAIL_ACT_T=2.0)
    _in_offboard(sim, Target.hold((0.0, 0.0, -5.0)))
    sim.run(1.1)
    assert sim.c.mode is FlightMode.HOLD
    sim.run(1.8)
    assert sim.c.mode is FlightMode.HOLD and sim.c.airborne
    sim.run(0.3)
    assert sim.c.mode is FlightMode.LAND
    sim.until(lambda: not sim.c.armed, 15)
    assert sim.c.body.on_ground


def test_offboard_loss_with_hold_action_holds_at_once():
    sim = Sim(COM_OBL_RC_ACT=OffboardLossAction.HOLD)
    _in_offboard(sim, Target.hold((0.0, 0.0, -5.0)))
    sim.run(1.2)
    assert sim.c.mode is FlightMode.HOLD


def test_ground_station_can_take_over_during_the_failsafe_delay():
    sim = Sim(COM_OBL_RC_ACT=OffboardLossAction.LAND, COM_FAIL_ACT_T=2.0)
    _in_offboard(sim, Target.hold((0.0, 0.0, -5.0)))
    sim.run(1.5)
    assert sim.c.set_mode(FlightMode.HOLD, sim.t) == ACCEPTED
    sim.run(3.0)
    assert sim.c.mode is FlightMode.HOLD and sim.c.airborne


def _hovering_with_a_ground_station(sim: Sim) -> tuple[float, float, float]:
    """Airborne in Hold, a ground station's heartbeat heard just now; where it hovers."""
    sim.airborne()
    sim.c.gcs_heartbeat(sim.t)
    return tuple(sim.c.body.pos)


def test_ground_station_loss_does_nothing_by_default():
    sim = Sim()
    _hovering_with_a_ground_station(sim)
    sim.run(12.0)  # COM_DL_LOSS_T is 10 s
    assert "Connection to ground station lost" in sim.texts()
    assert sim.c.mode is FlightMode.HOLD and not sim.c.failsafe and sim.c.airborne


def test_ground_station_loss_with_land_action_holds_then_lands_where_it_is():
    sim = Sim(NAV_DLL_ACT=DataLinkLossAction.LAND, COM_DL_LOSS_T=5, COM_FAIL_ACT_T=2.0)
    where = _hovering_with_a_ground_station(sim)
    sim.run(4.9)
    assert sim.c.mode is FlightMode.HOLD and not sim.c.failsafe
    sim.run(0.2)
    assert sim.c.failsafe and sim.c.mode is FlightMode.HOLD
    sim.run(2.0)
    assert sim.c.mode is FlightMode.LAND
    sim.until(lambda: not sim.c.armed, 30)
    assert sim.c.body.on_ground and math.dist(where[:2], sim.c.body.pos[:2]) < 0.5


def test_heartbeats_keep_the_ground_station_link_and_none_ever_heard_is_no_loss():
    sim = Sim(NAV_DLL_ACT=DataLinkLossAction.LAND, COM_DL_LOSS_T=5)
    _hovering_with_a_ground_station(sim)
    for _ in range(8):
        sim.run(1.0)
        sim.c.gcs_heartbeat(sim.t)
    assert sim.c.mode is FlightMode.HOLD and not sim.c.failsafe
    silent = Sim(NAV_DLL_ACT=DataLinkLossAction.LAND, COM_DL_LOSS_T=5)
    silent.airborne()
    silent.run(8.0)
    assert silent.c.mode is FlightMode.HOLD and not silent.c.failsafe


def test_ground_station_loss_while_landing_changes_nothing():
    sim = Sim(NAV_DLL_ACT=DataLinkLossAction.RETURN, COM_DL_LOSS_T=5, MIS_TAKEOFF_ALT=20.0)
    _hovering_with_a_ground_station(sim)
    assert sim.c.set_mode(FlightMode.LAND, sim.t) == ACCEPTED
    sim.run(6.0)
    assert "Connection to ground station lost" in sim.texts()
    assert sim.c.mode is FlightMode.LAND and sim.c.airborne and not sim.c.failsafe


def test_return_climbs_flies_home_and_lands():
    sim = Sim(RTL_RETURN_ALT=8.0, MPC_XY_CRUISE=4.0)
    _in_offboard(sim, Target.hold((10.0, 5.0, -5.0)))
    sim.run(4.0, Target.hold((10.0, 5.0, -5.0)))
    assert sim.c.set_mode(FlightMode.RETURN, sim.t) == ACCEPTED
    peak = 0.0
    while sim.c.armed:
        sim.run(0.1)
        peak = max(peak, sim.c.body.height)
        assert sim.t < 60
    assert peak == pytest.approx(8.0, abs=0.3)
    assert math.hypot(sim.c.body.pos[0] - sim.c.home[0], sim.c.body.pos[1] - sim.c.home[1]) < 0.5


def test_refused_arming_fault_denies_arming():
    sim = Sim(Faults(refuse_arming=True))
    assert sim.c.arming_denial(sim.t) is not None
    assert sim.c.arm(sim.t) == REJECTED and not sim.c.armed


def test_refused_offboard_fault_rejects_offboard_even_on_the_ground():
    sim = Sim(Faults(refuse_offboard=True))
    assert sim.c.set_mode(FlightMode.OFFBOARD, sim.t) == REJECTED
    assert sim.c.set_mode(FlightMode.HOLD, sim.t) == ACCEPTED


def test_gps_loss_refuses_arming_and_lands_a_flying_vehicle():
    grounded = Sim(Faults(gps_lost_at=0.5))
    grounded.run(1.0)
    assert grounded.c.arm(grounded.t) == REJECTED
    flying = Sim(Faults(gps_lost_at=8.0, gps_back_at=9.0))
    flying.airborne()
    flying.run(8.5 - flying.t)
    assert flying.c.mode is FlightMode.LAND and "GPS fix lost" in flying.texts()
    flying.run(1.0)
    assert flying.c.gps_ok(flying.t) and flying.c.mode is FlightMode.LAND


def test_stick_modes_and_mission_cannot_arm_or_be_entered_in_flight():
    sim = Sim()
    assert sim.c.set_mode(FlightMode.MANUAL, sim.t) == ACCEPTED
    assert sim.c.arm(sim.t) == REJECTED
    sim.c.set_mode(FlightMode.HOLD, sim.t)
    sim.airborne()
    assert sim.c.set_mode(FlightMode.STABILIZED, sim.t) == REJECTED
    assert sim.c.set_mode(FlightMode.MISSION, sim.t) == REJECTED
    assert sim.c.set_mode(FlightMode.POSCTL, sim.t) == ACCEPTED


def test_critical_battery_refuses_arming_low_battery_only_warns():
    critical = Sim(Faults(battery_pct=6.0))
    assert critical.c.battery_warning == mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL
    assert critical.c.arm(critical.t) == REJECTED
    low = Sim(Faults(battery_pct=14.0))
    assert low.c.battery_warning == mavlink.MAV_BATTERY_CHARGE_STATE_LOW
    assert low.c.arm(low.t) == ACCEPTED


def test_battery_reaching_critical_in_flight_lands_when_com_low_bat_act_says_so():
    sim = Sim(Faults(battery_pct=7.5), COM_LOW_BAT_ACT=LowBatteryAction.LAND)
    sim.airborne()
    sim.until(lambda: sim.c.mode is FlightMode.LAND, 30)  # drains 1/1200 per s in flight
    assert "Critical battery" in sim.texts()


def test_same_inputs_same_flight():
    def flight():
        sim = Sim()
        _in_offboard(sim, Target.hold((3.0, -2.0, -6.0), yaw=0.5))
        return tuple(sim.c.body.pos), sim.c.body.quaternion(), sim.c.mode

    assert flight() == flight()
