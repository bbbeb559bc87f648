"""PX4's own conventions, in one place: both sides of the radio link import them.

The ground station decodes heartbeats and picks ports with these; the fake
autopilot (`clipswarm_gcs.sitl.fake`) behaves by them. Everything here is a fact
about PX4 (SITL port layout, custom-mode encoding, parameter names and their
defaults, telemetry rates of the onboard link), not a choice of this project,
so a change of PX4 version is a change of this file only.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum, IntEnum


# --- SITL port and id layout (ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink) ---

API_PORT_BASE = 14540
"""Instance i (i < 10) sends its API/offboard link to UDP 14540 + i."""
API_BIND_PORT_BASE = 14580
"""Instance i binds UDP 14580 + i for that link."""
SHARED_API_PORT = 14549
"""Instances 10 and above all send their API link here (told apart by sysid)."""
SEPARATE_PORT_INSTANCES = 10
AUTOPILOT_COMPONENT_ID = 1
"""MAV_COMP_ID_AUTOPILOT1: MAVSDK treats only this component as the autopilot."""
FORCE_MAGIC = 21196
"""param2 of COMPONENT_ARM_DISARM that forces it (disarm in air = kill)."""

MAX_SYSTEM_ID = 254
"""The highest MAVLink system id a vehicle has here, and so the most vehicles one ground station
flies: it flies the whole fleet through one MAVSDK instance, which tells systems apart by system
id alone, and a system id is one byte where 0 is broadcast and 255 is by convention a ground
station's own (QGroundControl's). A fake fleet is as large, its vehicles told apart the same way;
larger generated fleets are for planning only (their ids repeat, so they cannot fly)."""

SITL_HOME: tuple[float, float, float] = (47.397742, 8.545594, 488.0)
"""PX4 SITL's default home (PX4_HOME_LAT/LON/ALT): latitude, longitude (degrees) and metres above mean sea
level; `frames.GeoPoint(*SITL_HOME)` where a point is wanted. Numbers, so that reading PX4's constants
(the command line does, for its defaults) loads no numpy or pydantic."""


def sitl_system_id(instance: int) -> int:
    """MAV_SYS_ID of SITL instance `instance` (0-based)."""
    return instance + 1


def sitl_api_port(instance: int) -> int:
    """The UDP port SITL instance `instance` sends its API link to."""
    return API_PORT_BASE + instance if instance < SEPARATE_PORT_INSTANCES else SHARED_API_PORT


# --- custom mode (HEARTBEAT.custom_mode, DO_SET_MODE param2/param3) ---


class MainMode(IntEnum):
    """PX4_CUSTOM_MAIN_MODE_*."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class AutoSubMode(IntEnum):
    """PX4_CUSTOM_SUB_MODE_AUTO_* (sub modes of MainMode.AUTO)."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


def encode_custom_mode(main: int, sub: int = 0) -> int:
    """HEARTBEAT.custom_mode: main mode in byte 2, sub mode in byte 3."""
    return (main & 0xFF) << 16 | (sub & 0xFF) << 24


def decode_custom_mode(custom_mode: int) -> tuple[int, int]:
    """(main, sub) from HEARTBEAT.custom_mode."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


class FlightMode(Enum):
    """The navigation states a PX4 multicopter reports, as (main, sub) custom modes."""

    MANUAL = (MainMode.MANUAL, 0)
    ALTCTL = (MainMode.ALTCTL, 0)
    POSCTL = (MainMode.POSCTL, 0)
    STABILIZED = (MainMode.STABILIZED, 0)
    ACRO = (MainMode.ACRO, 0)
    OFFBOARD = (MainMode.OFFBOARD, 0)
    READY = (MainMode.AUTO, AutoSubMode.READY)
    TAKEOFF = (MainMode.AUTO, AutoSubMode.TAKEOFF)
    HOLD = (MainMode.AUTO, AutoSubMode.LOITER)
    MISSION = (MainMode.AUTO, AutoSubMode.MISSION)
    RETURN = (MainMode.AUTO, AutoSubMode.RTL)
    LAND = (MainMode.AUTO, AutoSubMode.LAND)

    @property
    def custom_mode(self) -> int:
        return encode_custom_mode(*self.value)

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> FlightMode | None:
        """Decode a heartbeat's custom_mode; None for a mode PX4 multicopters don't report."""
        main, sub = decode_custom_mode(custom_mode)
        if main != MainMode.AUTO:
            sub = 0
        return _BY_MODE.get((main, sub))


_BY_MODE = {(int(m.value[0]), int(m.value[1])): m for m in FlightMode}


# --- parameters ---


class OffboardLossAction(IntEnum):
    """Values of COM_OBL_RC_ACT: what PX4 does when offboard setpoints stop for COM_OF_LOSS_T (failsafe.cpp,
    `fromOffboardLossActParam`; PX4 main names 2 "Stabilized", earlier releases "Manual")."""

    POSITION = 0
    ALTITUDE = 1
    MANUAL = 2
    RETURN = 3
    LAND = 4
    HOLD = 5
    TERMINATE = 6
    DISARM = 7


class DataLinkLossAction(IntEnum):
    """Values of NAV_DLL_ACT: what PX4 does when no ground station heartbeat came for COM_DL_LOSS_T
    (failsafe.cpp, `gcs_connection_loss_failsafe_mode`; 4 is unused). PX4 ignores the loss while landing."""

    DISABLED = 0
    HOLD = 1
    RETURN = 2
    LAND = 3
    TERMINATE = 5
    DISARM = 6


class LowBatteryAction(IntEnum):
    """Values of COM_LOW_BAT_ACT."""

    WARNING = 0
    LAND = 2
    RETURN_OR_LAND = 3
    """Return at the critical level, land at the emergency level."""


@dataclass(frozen=True)
class Param:
    """One PX4 parameter: MAVLink carries REAL32 as float, INT32 bytewise in the float field."""

    name: str
    is_int: bool
    default: float
    unit: str
    doc: str


_PARAM_LIST = [
    Param("MIS_TAKEOFF_ALT", False, 2.5, "m", "takeoff altitude above home"),
    Param("COM_OF_LOSS_T", False, 1.0, "s", "offboard setpoints older than this are a loss"),
    Param("COM_OBL_RC_ACT", True, OffboardLossAction.POSITION, "", "offboard loss action (OffboardLossAction)"),
    Param("NAV_DLL_ACT", True, DataLinkLossAction.DISABLED, "", "ground station link loss action (DataLinkLossAction)"),
    Param("COM_DL_LOSS_T", True, 10, "s", "no ground station heartbeat for this long is a link loss (5-300)"),
    Param("COM_FAIL_ACT_T", False, 5.0, "s", "hold this long before a land/return failsafe acts"),
    Param("COM_DISARM_LAND", False, 2.0, "s", "auto-disarm this long after landing"),
    Param("COM_DISARM_PRFLT", False, 10.0, "s", "auto-disarm if armed this long without taking off"),
    Param("COM_LOW_BAT_ACT", True, LowBatteryAction.WARNING, "", "low battery action (LowBatteryAction)"),
    Param("BAT_LOW_THR", False, 0.15, "", "battery fraction that warns"),
    Param("BAT_CRIT_THR", False, 0.07, "", "battery fraction that is critical (no arming)"),
    Param("BAT_EMERGEN_THR", False, 0.05, "", "battery fraction that is an emergency"),
    Param("BAT1_N_CELLS", True, 4, "", "cells in series"),
    Param("RTL_RETURN_ALT", False, 60.0, "m", "return altitude above home"),
    Param("MPC_XY_VEL_MAX", False, 12.0, "m/s", "horizontal speed limit"),
    Param("MPC_XY_CRUISE", False, 5.0, "m/s", "horizontal speed in auto modes"),
    Param("MPC_Z_VEL_MAX_UP", False, 3.0, "m/s", "climb rate limit"),
    Param("MPC_Z_VEL_MAX_DN", False, 1.5, "m/s", "descent rate limit"),
    Param("MPC_ACC_HOR", False, 3.0, "m/s^2", "horizontal acceleration in auto modes"),
    Param("MPC_ACC_UP_MAX", False, 4.0, "m/s^2", "upward acceleration limit"),
    Param("MPC_ACC_DOWN_MAX", False, 3.0, "m/s^2", "downward acceleration limit"),
    Param("MPC_TKO_SPEED", False, 1.5, "m/s", "climb rate in takeoff"),
    Param("MPC_LAND_SPEED", False, 0.7, "m/s", "descent rate near the ground when landing"),
    Param("MPC_LAND_ALT1", False, 10.0, "m", "below this height landing slows down from MPC_Z_V_AUTO_DN"),
    Param("MPC_LAND_ALT2", False, 5.0, "m", "below this height landing descends at MPC_LAND_SPEED"),
    Param("MPC_Z_V_AUTO_DN", False, 1.0, "m/s", "descent rate in auto modes"),
    Param("MPC_XY_P", False, 0.95, "1/s", "horizontal position gain"),
    Param("MPC_Z_P", False, 1.0, "1/s", "vertical position gain"),
    Param("MPC_XY_VEL_P_ACC", False, 1.8, "1/s", "horizontal velocity gain"),
    Param("MPC_XY_VEL_I_ACC", False, 0.4, "1/s^2", "horizontal velocity integral gain"),
    Param("MPC_XY_VEL_D_ACC", False, 0.2, "", "horizontal velocity derivative gain"),
    Param("MPC_Z_VEL_P_ACC", False, 4.0, "1/s", "vertical velocity gain"),
    Param("MPC_Z_VEL_I_ACC", False, 2.0, "1/s^2", "vertical velocity integral gain"),
    Param("MPC_Z_VEL_D_ACC", False, 0.0, "", "vertical velocity derivative gain"),
    Param("MPC_TILTMAX_AIR", False, 45.0, "deg", "tilt limit in flight"),
    Param("MPC_THR_HOVER", False, 0.5, "", "hover thrust"),
    Param("MPC_THR_MIN", False, 0.12, "", "minimum collective thrust in flight"),
    Param("MPC_THR_MAX", False, 1.0, "", "maximum collective thrust"),
    Param("MPC_THR_XY_MARG", False, 0.3, "", "horizontal thrust kept in reserve when vertical thrust saturates"),
    Param("MPC_YAWRAUTO_MAX", False, 45.0, "deg/s", "yaw rate limit"),
]
PARAMS: dict[str, Param] = {p.name: p for p in sorted(_PARAM_LIST, key=lambda p: p.name)}
"""The parameters PX4 exposes that matter to a swarm GCS, sorted by name (PX4's index order)."""

# --- telemetry of the onboard (API) link: mavlink_main.cpp, MAVLINK_MODE_ONBOARD ---

ONBOARD_STREAM_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 5.0,
    "EXTENDED_SYS_STATE": 5.0,
    "HOME_POSITION": 0.5,
    "GLOBAL_POSITION_INT": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "ATTITUDE_QUATERNION": 50.0,
    "BATTERY_STATUS": 0.5,
}

OFFBOARD_MIN_RATE_HZ = 2.0
"""Offboard mode is entered (in flight) or armed into only while setpoints come faster than this."""

FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 0xFF
"""AUTOPILOT_VERSION.flight_sw_version of PX4 v1.15.0 (release)."""

# --- lights: MAV_CMD_DO_SET_ACTUATOR on PX4's actuator set (FunctionActuatorSet.hpp) ---

SET_ACTUATOR_COMMAND = 187
"""MAV_CMD_DO_SET_ACTUATOR: param1-6 drive the outputs whose function is "Peripheral via Actuator
Set 1-6" (PWM_MAIN_FUNCn / PWM_AUX_FUNCn = 301-306), each from -1 to 1, NaN for the disarmed value;
param7 is the set's index (PX4 has set 0 only). Commander acknowledges it (ACCEPTED); the outputs
follow while the vehicle is armed."""
LIGHT_ACTUATORS = 3
"""Actuator set outputs 1, 2 and 3 carry a light's red, green and blue (this project's wiring)."""


def rgb_to_actuators(rgb: tuple[int, int, int]) -> tuple[float, float, float]:
    """A light colour (0-255 per channel) as the first three actuator-set values: 0 -> -1 (off), 255 -> 1."""
    return tuple(round(c / 127.5 - 1.0, 4) for c in rgb)  # type: ignore[return-value]


def actuators_to_rgb(values: tuple[float, ...]) -> tuple[int, int, int]:
    """The light colour the first three actuator-set values show; NaN (disarmed value) is off."""
    return tuple(0 if v != v else max(0, min(255, round((v + 1.0) * 127.5)))
                 for v in values[:LIGHT_ACTUATORS])  # type: ignore[return-value]
