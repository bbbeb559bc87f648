"""One fake PX4 on MAVLink 2: what it answers, what it streams, as PX4's mavlink module.

`FakeAutopilot.receive(msg, now)` takes a decoded message from the ground
station; `poll(now)` runs the vehicle up to `now` and returns the datagrams
due (one MAVLink 2 packet each, from sysid/component 1). The transport
(`fleet.py`) owns the sockets; nothing here blocks or touches the network, so
one process can run hundreds of these and tests can drive one by hand.

What PX4 does and the fake copies (mavlink_receiver.cpp, Commander.cpp):
- Commands (COMMAND_LONG or COMMAND_INT) for another system or component are
  ignored, with no ACK. Every other command gets one COMMAND_ACK: ACCEPTED,
  TEMPORARILY_REJECTED (arming or a mode PX4 refuses now; MAVSDK reports
  COMMAND_DENIED), DENIED, FAILED or UNSUPPORTED (unknown commands). One PX4
  quirk is kept: an ARM_DISARM whose param1 is neither 0 nor 1 gets only a
  STATUSTEXT, no ACK (MAVSDK times out).
- DO_SET_MODE with an unknown main mode changes nothing and is ACCEPTED; an
  unknown AUTO sub mode is rejected.
- SET_MESSAGE_INTERVAL is honoured for every stream below (FAILED for others);
  REQUEST_MESSAGE sends the message once (DENIED for one it does not have).
- SET_POSITION_TARGET_LOCAL_NED: frames LOCAL_NED and BODY_NED (velocity,
  acceleration) only; an unsupported frame, FORCE, or a setpoint with nothing
  left after type_mask gets a STATUSTEXT and is dropped. Non-finite components
  count as not set. Setpoints carry no ACK.
- PARAM protocol: REQUEST_LIST, REQUEST_READ (by name or index) and SET answer
  PARAM_VALUE; unknown names and wrong types get a STATUSTEXT and no PARAM_VALUE.
- A HEARTBEAT of type GCS is the ground station's link being up (NAV_DLL_ACT
  acts in `Commander` once COM_DL_LOSS_T passes without one).
- DO_SET_ACTUATOR (the ground station's light, `px4.rgb_to_actuators`) is ACCEPTED
  and sets the actuator set's outputs (param7 0), whose first three are the
  vehicle's `light`; like PX4, set indices other than 0 change nothing.
Faults (faults.py) act here: a lost link drops everything both ways, packet
loss drops single packets either way (seeded, so runs repeat), slow ACKs leave
late, a setpoint offset shifts every offboard position setpoint; without GPS
the position streams stop (PX4 sends LOCAL_POSITION_NED and GLOBAL_POSITION_INT
only while its estimate is valid) and the GPS health bit drops; refused
arming/offboard, GPS loss and low battery act in `Commander`.
"""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from clipswarm_gcs.px4 import (
    AUTOPILOT_COMPONENT_ID,
    FLIGHT_SW_VERSION,
    FORCE_MAGIC,
    ONBOARD_STREAM_RATES_HZ,
    SET_ACTUATOR_COMMAND,
    AutoSubMode,
    FlightMode,
    MainMode,
    actuators_to_rgb,
    decode_custom_mode,
)
from clipswarm_gcs.frames import GeoPoint
from clipswarm_gcs.sitl.fake.commander import ACCEPTED, IN_AIR, Commander
from clipswarm_gcs.sitl.fake.dynamics import NAN, Battery, Target
from clipswarm_gcs.sitl.fake.faults import Faults
from clipswarm_gcs.sitl.fake.params import ParamError, ParamStore

M = mavlink
SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
           | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS
           | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_BATTERY
           | M.MAV_SYS_STATUS_PREARM_CHECK)
CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
IGNORE_POS = M.POSITION_TARGET_TYPEMASK_X_IGNORE, M.POSITION_TARGET_TYPEMASK_Y_IGNORE, \
    M.POSITION_TARGET_TYPEMASK_Z_IGNORE
IGNORE_VEL = M.POSITION_TARGET_TYPEMASK_VX_IGNORE, M.POSITION_TARGET_TYPEMASK_VY_IGNORE, \
    M.POSITION_TARGET_TYPEMASK_VZ_IGNORE
IGNORE_ACC = M.POSITION_TARGET_TYPEMASK_AX_IGNORE, M.POSITION_TARGET_TYPEMASK_AY_IGNORE, \
    M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
NO_VOLTAGE = 0xFFFF
V2_HEADER = struct.Struct("<BBBBBBBHB")
V2_CRC = struct.Struct("<H")
PHYSICS_PERIOD_S = 0.015  # the vehicle moves at most about 60 times a second, however often it is polled
STATUSTEXT_REPEAT_S = 1.0  # the same line is not repeated more often than this
MODE_FLAGS = {  # base_mode bits PX4 adds to CUSTOM_MODE_ENABLED for each mode
    FlightMode.MANUAL: M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
    FlightMode.STABILIZED: M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED,
    FlightMode.ACRO: M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
    FlightMode.ALTCTL: M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED,
    FlightMode.POSCTL: M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
    | M.MAV_MODE_FLAG_GUIDED_ENABLED,
}
AUTO_FLAGS = M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
AUTO_SUB_MODES = {AutoSubMode.TAKEOFF: FlightMode.TAKEOFF, AutoSubMode.LOITER: FlightMode.HOLD,
                  AutoSubMode.MISSION: FlightMode.MISSION, AutoSubMode.RTL: FlightMode.RETURN,
                  AutoSubMode.LAND: FlightMode.LAND}
PLAIN_MAIN_MODES = {MainMode.MANUAL: FlightMode.MANUAL, MainMode.ALTCTL: FlightMode.ALTCTL,
                    MainMode.POSCTL: FlightMode.POSCTL, MainMode.ACRO: FlightMode.ACRO,
                    MainMode.STABILIZED: FlightMode.STABILIZED, MainMode.OFFBOARD: FlightMode.OFFBOARD}


class _Outbox:
    """The file pymavlink 'writes' packets to: they are collected, not sent."""

    def __init__(self) -> None:
        self.packets: list[bytes] = []

    def write(self, packet: bytes) -> None:
        self.packets.append(packet)


@dataclass
class _Stream:
    send: Callable[[float], None]
    interval: float  # seconds; 0 = off
    default: float
    next_due: float


@dataclass
class _DelayedAck:
    due: float
    command: int
    result: int
    target_system: int
    target_component: int


@dataclass
class Counters:
    """What one vehicle saw, for tests and the benchmark."""

    received: int = 0
    dropped_in: int = 0
    sent: int = 0
    dropped_out: int = 0
    setpoints: int = 0
    commands: int = 0


def _finite(x: float) -> float:
    return x if math.isfinite(x) else NAN


def _as_int(x: float, default: int = 0) -> int:
    return int(x) if math.isfinite(x) else default


class FakeAutopilot:
    """A PX4 multicopter seen through its MAVLink API link."""

    def __init__(self, sysid: int, boot_point: GeoPoint, now: float, *, faults: Faults | None = None,
                 params: Mapping[str, float] | None = None, seed: int = 0) -> None:
        self.sysid = sysid
        self.boot_point = boot_point
        self.params = ParamStore(params)
        self.faults = faults or Faults()
        self.commander = Commander(self.params, self.faults, now, rng=random.Random(f"clipswarm-fake:{seed}:{sysid}:body"))
        self.counters = Counters()
        self._boot = self._moved_at = now
        self._rng_in = random.Random(f"clipswarm-fake:{seed}:{sysid}:in")
        self._rng_out = random.Random(f"clipswarm-fake:{seed}:{sysid}:out")
        self._loss = self.faults.packet_loss_pct / 100.0
        self._outbox = _Outbox()
        self.mav = mavlink.MAVLink(self._outbox, srcSystem=sysid, srcComponent=AUTOPILOT_COMPONENT_ID)
        self._delayed: list[_DelayedAck] = []
        self._home_version_sent = 0
        self._last_text: dict[str, float] = {}
        self.light: tuple[int, int, int] | None = None  # RGB 0-255 the light shows; None: never set
        phase = (sysid * 0.6180339887) % 1.0  # spread the fleet's packets over each period
        senders: dict[int, Callable[[float], None]] = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._send_heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self._send_sys_status,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._send_extended_sys_state,
            M.MAVLINK_MSG_ID_HOME_POSITION: self._send_home_position,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._send_global_position_int,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._send_local_position_ned,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._send_attitude_quaternion,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self._send_battery_status,
        }
        self._streams: dict[int, _Stream] = {}
        for name, hz in ONBOARD_STREAM_RATES_HZ.items():
            msg_id, interval = getattr(M, f"MAVLINK_MSG_ID_{name}"), 1.0 / hz
            self._streams[msg_id] = _Stream(senders[msg_id], interval, interval, now + phase * interval)
        self._next_due = min(s.next_due for s in self._streams.values())
        self._handlers: dict[int, Callable[[mavlink.MAVLink_message, float], None]] = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._on_heartbeat,
            M.MAVLINK_MSG_ID_COMMAND_LONG: self._on_command_long,
            M.MAVLINK_MSG_ID_COMMAND_INT: self._on_command_int,
            M.MAVLINK_MSG_ID_SET_MODE: self._on_set_mode,
            M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: self._on_setpoint,
            M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._on_param_request_list,
            M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._on_param_request_read,
            M.MAVLINK_MSG_ID_PARAM_SET: self._on_param_set,
            M.MAVLINK_MSG_ID_PING: self._on_ping,
            M.MAVLINK_MSG_ID_TIMESYNC: self._on_timesync,
        }

    def set_faults(self, faults: Faults) -> None:
        """Change what goes wrong while flying (e.g. a link loss from now); battery_pct counts at boot only."""
        self.faults = self.commander.faults = faults
        self._loss = faults.packet_loss_pct / 100.0

    # --- the two entry points ---

    def receive(self, msg: mavlink.MAVLink_message, now: float) -> None:
        """Handle one message from the ground station (arrived at `now`)."""
        if not self.faults.link_up(now) or (self._loss and self._rng_in.random() < self._loss):
            self.counters.dropped_in += 1
            return
        self.counters.received += 1
        handler = self._handlers.get(msg.get_msgId())
        if handler is not None:
            handler(msg, now)

    def poll(self, now: float) -> list[bytes]:
        """Fly up to `now`; the MAVLink packets to send."""
        commander = self.commander
        if now - self._moved_at >= PHYSICS_PERIOD_S:
            self._moved_at = now
            commander.update(now)
        if commander.events:
            for event in commander.events:
                self._statustext(event.severity, event.text, now)
            commander.events.clear()
        if commander.home_version != self._home_version_sent:  # PX4 announces a new home at once
            self._home_version_sent = commander.home_version
            self._send_home_position(now)
        if now >= self._next_due:
            next_due = math.inf
            for stream in self._streams.values():
                if not stream.interval:
                    continue
                if now >= stream.next_due:
                    stream.send(now)
                    stream.next_due += stream.interval
                    if now >= stream.next_due:  # polled late: one more keeps the rate, more would be a burst
                        stream.send(now)
                        stream.next_due = max(stream.next_due + stream.interval, now)
                if stream.next_due < next_due:
                    next_due = stream.next_due
            self._next_due = next_due
        if self._delayed:
            due = [a for a in self._delayed if a.due <= now]
            for ack in due:
                self._delayed.remove(ack)
                self.mav.command_ack_send(ack.command, ack.result, target_system=ack.target_system,
                                          target_component=ack.target_component)
        packets = self._outbox.packets
        if not packets:
            return packets
        self._outbox.packets = []
        if not self.faults.link_up(now):
            self.counters.dropped_out += len(packets)
            return []
        if self._loss:
            kept = [p for p in packets if self._rng_out.random() >= self._loss]
            self.counters.dropped_out += len(packets) - len(kept)
            packets = kept
        self.counters.sent += len(packets)
        return packets

    # --- helpers ---

    def time_boot_ms(self, now: float) -> int:
        return int((now - self._boot) * 1000.0) & 0xFFFFFFFF

    def _for_me(self, target_system: int, target_component: int) -> bool:
        return target_system in (0, self.sysid) and target_component in (0, AUTOPILOT_COMPONENT_ID)

    def _statustext(self, severity: int, text: str, now: float) -> None:
        last = self._last_text.get(text)
        if last is not None and now - last < STATUSTEXT_REPEAT_S:
            return
        self._last_text[text] = now
        self.mav.statustext_send(severity, text.encode()[:50])

    def _ack(self, msg: mavlink.MAVLink_message, command: int, result: int, now: float) -> None:
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if self.faults.ack_delay_s > 0:
            self._delayed.append(_DelayedAck(now + self.faults.ack_delay_s, command, result, sysid, compid))
        else:
            self.mav.command_ack_send(command, result, target_system=sysid, target_component=compid)

    # --- commands ---

    def _on_command_long(self, msg: mavlink.MAVLink_message, now: float) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(msg, msg.command, params, now)

    def _on_command_int(self, msg: mavlink.MAVLink_message, now: float) -> None:
        unset = msg.x == 0x7FFFFFFF and msg.y == 0x7FFFFFFF
        lat = NAN if unset else msg.x / 1e7
        lon = NAN if unset else msg.y / 1e7
        params = (msg.param1, msg.param2, msg.param3, msg.param4, lat, lon, msg.z)
        self._command(msg, msg.command, params, now)

    def _command(self, msg: mavlink.MAVLink_message, command: int, p: tuple[float, ...], now: float) -> None:
        if not self._for_me(msg.target_system, msg.target_component):
            return  # PX4: "Ignore command ... to other system", no ACK
        self.counters.commands += 1
        result = self._execute(command, p, now)
        if result is not None:
            self._ack(msg, command, result, now)

    def _execute(self, command: int, p: tuple[float, ...], now: float) -> int | None:
        """MAV_RESULT of a command; None where PX4 sends no ACK."""
        c = self.commander
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            action = round(p[0]) if math.isfinite(p[0]) else None
            if action not in (0, 1):
                self._statustext(M.MAV_SEVERITY_CRITICAL, f"Unsupported ARM_DISARM param: {p[0]:.3f}", now)
                return None
            forced = math.isfinite(p[1]) and round(p[1]) == FORCE_MAGIC
            return c.arm(now) if action == 1 else c.disarm(now, forced)
        if command == M.MAV_CMD_NAV_TAKEOFF:
            height = None
            if math.isfinite(p[6]):  # PX4 reads param7 as AMSL altitude
                ground_z = c.home[2] if c.armed else c.body.pos[2]
                height = p[6] - (self.boot_point.alt - ground_z)
            return c.takeoff(now, height)
        if command == M.MAV_CMD_NAV_LAND:
            return c.set_mode(FlightMode.LAND, now)
        if command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return c.set_mode(FlightMode.RETURN, now)
        if command == M.MAV_CMD_DO_SET_MODE:
            return self._set_mode(_as_int(p[0]), _as_int(p[1]), _as_int(p[2]), now)
        if command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(_as_int(p[0], -1), p[1])
        if command == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            stream = self._streams.get(_as_int(p[0], -1))
            interval_us = -1 if stream is None or not stream.interval else int(stream.interval * 1e6)
            self.mav.message_interval_send(_as_int(p[0], 0) & 0xFFFF, interval_us)
            return ACCEPTED
        if command == M.MAV_CMD_REQUEST_MESSAGE:
            return self._send_requested(_as_int(p[0], -1), now)
        if command == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return self._send_requested(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, now)
        if command == M.MAV_CMD_GET_HOME_POSITION:
            return self._send_requested(M.MAVLINK_MSG_ID_HOME_POSITION, now)
        if command == M.MAV_CMD_RUN_PREARM_CHECKS:
            return ACCEPTED
        if command == SET_ACTUATOR_COMMAND:
            if _as_int(p[6]) == 0:
                self.light = actuators_to_rgb(p)
            return ACCEPTED
        return M.MAV_RESULT_UNSUPPORTED

    def _set_mode(self, base_mode: int, main: int, sub: int, now: float) -> int:
        """DO_SET_MODE as Commander::handle_command decodes it."""
        mode: FlightMode | None = None
        if base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            if main == MainMode.AUTO:
                if sub == 0:
                    mode = FlightMode.MISSION
                elif sub in AUTO_SUB_MODES:
                    mode = AUTO_SUB_MODES[AutoSubMode(sub)]
                else:
                    self._statustext(M.MAV_SEVERITY_CRITICAL, "Unsupported auto mode", now)
                    return M.MAV_RESULT_TEMPORARILY_REJECTED
            else:
                mode = PLAIN_MAIN_MODES.get(main)
        elif base_mode & M.MAV_MODE_FLAG_AUTO_ENABLED:
            mode = FlightMode.MISSION
        elif base_mode & M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED:
            if base_mode & M.MAV_MODE_FLAG_GUIDED_ENABLED:
                mode = FlightMode.POSCTL
            elif base_mode & M.MAV_MODE_FLAG_STABILIZE_ENABLED:
                mode = FlightMode.STABILIZED
            else:
                mode = FlightMode.MANUAL
        if mode is None:
            return ACCEPTED  # PX4: nothing to change is not an error
        if mode is FlightMode.TAKEOFF:
            return self.commander.takeoff(now)
        return self.commander.set_mode(mode, now)

    def _set_interval(self, msg_id: int, interval_us: float) -> int:
        stream = self._streams.get(msg_id)
        if stream is None or not math.isfinite(interval_us):
            return M.MAV_RESULT_FAILED
        if interval_us < 0:
            stream.interval = 0.0
        else:
            stream.interval = stream.default if interval_us == 0 else interval_us / 1e6
            stream.next_due = self._next_due = 0.0  # start the new rate now
        return ACCEPTED

    def _send_requested(self, msg_id: int, now: float) -> int:
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self.mav.autopilot_version_send(
                CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                0x5058_3400_0000_0000 | self.sysid)
        elif msg_id in self._streams:
            self._streams[msg_id].send(now)
        else:
            return M.MAV_RESULT_DENIED
        return ACCEPTED

    def _on_set_mode(self, msg: mavlink.MAVLink_message, now: float) -> None:
        """Legacy SET_MODE: PX4 turns it into DO_SET_MODE and acknowledges that."""
        if msg.target_system != self.sysid:
            return
        result = self._set_mode(msg.base_mode, *decode_custom_mode(msg.custom_mode), now)
        self._ack(msg, M.MAV_CMD_DO_SET_MODE, result, now)

    # --- offboard setpoints ---

    def _on_setpoint(self, msg: mavlink.MAVLink_message, now: float) -> None:
        if not self._for_me(msg.target_system, msg.target_component):
            return
        mask, frame = msg.type_mask, msg.coordinate_frame
        vel = tuple(NAN if mask & bit else _finite(v) for bit, v in zip(IGNORE_VEL, (msg.vx, msg.vy, msg.vz)))
        acc = tuple(NAN if mask & bit else _finite(a) for bit, a in zip(IGNORE_ACC, (msg.afx, msg.afy, msg.afz)))
        if frame == M.MAV_FRAME_LOCAL_NED:
            offset = self.faults.setpoint_offset_m or (0.0, 0.0, 0.0)
            pos = tuple(NAN if mask & bit else _finite(v) + o
                        for bit, v, o in zip(IGNORE_POS, (msg.x, msg.y, msg.z), offset))
        elif frame == M.MAV_FRAME_BODY_NED:
            pos = (NAN, NAN, NAN)
            vel, acc = self._body_to_local(vel), self._body_to_local(acc)
        else:
            self._statustext(M.MAV_SEVERITY_CRITICAL,
                             f"SET_POSITION_TARGET_LOCAL_NED coordinate frame {frame} unsupported", now)
            return
        if mask & M.POSITION_TARGET_TYPEMASK_FORCE_SET and any(a == a for a in acc):
            self._statustext(M.MAV_SEVERITY_CRITICAL, "SET_POSITION_TARGET_LOCAL_NED force not supported", now)
            return
        if not any(v == v for v in pos + vel + acc):
            self._statustext(M.MAV_SEVERITY_CRITICAL, "SET_POSITION_TARGET_LOCAL_NED invalid", now)
            return
        yaw = NAN if mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE else _finite(msg.yaw)
        self.counters.setpoints += 1
        self.commander.setpoint(Target(pos, vel, acc, yaw), now)

    def _body_to_local(self, v: tuple[float, ...]) -> tuple[float, float, float]:
        """Rotate a body-frame vector by yaw; PX4 drops it whole if any part is ignored."""
        if any(x != x for x in v):
            return NAN, NAN, NAN
        c, s = math.cos(self.commander.body.yaw), math.sin(self.commander.body.yaw)
        return c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]

    # --- parameters ---

    def _send_param(self, name: str) -> None:
        value, kind = self.params.wire(name)
        names = self.params.names
        self.mav.param_value_send(name.encode(), value, kind, len(names), names.index(name))

    def _on_param_request_list(self, msg: mavlink.MAVLink_message, now: float) -> None:
        if self._for_me(msg.target_system, msg.target_component):
            for name in self.params.names:
                self._send_param(name)

    def _on_param_request_read(self, msg: mavlink.MAVLink_message, now: float) -> None:
        if not self._for_me(msg.target_system, msg.target_component):
            return
        names = self.params.names
        if msg.param_index >= 0:
            if msg.param_index < len(names):
                self._send_param(names[msg.param_index])
        elif msg.param_id in names:
            self._send_param(msg.param_id)

    def _on_param_set(self, msg: mavlink.MAVLink_message, now: float) -> None:
        if not self._for_me(msg.target_system, msg.target_component):
            return
        try:
            self.params.set_from_wire(msg.param_id, msg.param_value, msg.param_type)
        except ParamError as err:
            self._statustext(M.MAV_SEVERITY_ERROR, f"[pm] {err}", now)
            return
        self._send_param(msg.param_id)

    # --- small protocols ---

    def _on_heartbeat(self, msg: mavlink.MAVLink_message, now: float) -> None:
        if msg.type == M.MAV_TYPE_GCS:  # what PX4 counts as its link to a ground station (COM_DL_LOSS_T)
            self.commander.gcs_heartbeat(now)

    def _on_ping(self, msg: mavlink.MAVLink_message, now: float) -> None:
        if msg.target_system == 0 and msg.target_component == 0:  # a request, not a reply
            self.mav.ping_send(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent())

    def _on_timesync(self, msg: mavlink.MAVLink_message, now: float) -> None:
        if msg.tc1 == 0:  # a request
            self.mav.timesync_send(int((now - self._boot) * 1e9), msg.ts1)

    # --- telemetry ---

    def _send_heartbeat(self, now: float) -> None:
        c = self.commander
        flags = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MODE_FLAGS.get(c.mode, AUTO_FLAGS)
        if c.armed:
            flags |= M.MAV_MODE_FLAG_SAFETY_ARMED
        state = M.MAV_STATE_CRITICAL if c.failsafe else M.MAV_STATE_ACTIVE if c.armed else M.MAV_STATE_STANDBY
        self.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, flags, c.mode.custom_mode, state)

    def _send_sys_status(self, now: float) -> None:
        c = self.commander
        health = SENSORS
        if not c.gps_ok(now):
            health &= ~M.MAV_SYS_STATUS_SENSOR_GPS
        if c.battery_warning >= M.MAV_BATTERY_CHARGE_STATE_CRITICAL:
            health &= ~M.MAV_SYS_STATUS_SENSOR_BATTERY
        if not c.armed and c.arming_denial(now) is not None:
            health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
        bat = c.battery
        self.mav.sys_status_send(SENSORS, SENSORS, health, 250, int(bat.voltage * 1000),
                                 int(bat.current_a * 100), round(bat.remaining * 100), 0, 0, 0, 0, 0, 0)

    def _send_extended_sys_state(self, now: float) -> None:
        self.mav.extended_sys_state_send(M.MAV_VTOL_STATE_UNDEFINED, self.commander.landed_state)

    def geodetic(self, north: float, east: float, down: float) -> GeoPoint:
        """Where a point of this vehicle's local NED frame is on the earth, as PX4 reports it: its
        map projection at the boot point (the estimator's origin)."""
        return self.boot_point.offset(north, east, -down)

    def _send_home_position(self, now: float) -> None:
        c = self.commander
        home = c.home
        where = self.geodetic(*home)
        half = c.home_yaw / 2.0
        self.mav.home_position_send(int(round(where.lat * 1e7)), int(round(where.lon * 1e7)),
                                    int(round(where.alt * 1000)),
                                    home[0], home[1], home[2], [math.cos(half), 0.0, 0.0, math.sin(half)],
                                    0.0, 0.0, 0.0, int((now - self._boot) * 1e6))

    def _send_global_position_int(self, now: float) -> None:
        c = self.commander
        if not c.gps_ok(now):
            return  # PX4 streams position only while its estimate is valid (no GPS, no flow: not)
        pos, vel = c.body.pos, c.body.vel
        where = self.geodetic(*pos)
        heading = int(round(math.degrees(c.body.yaw) * 100)) % 36000
        self._pack_v2(mavlink.MAVLink_global_position_int_message,
                      self.time_boot_ms(now), int(round(where.lat * 1e7)), int(round(where.lon * 1e7)),
                      int(round(where.alt * 1000)), int(round((c.home[2] - pos[2]) * 1000)),
                      int(round(vel[0] * 100)), int(round(vel[1] * 100)), int(round(vel[2] * 100)), heading)

    def _send_local_position_ned(self, now: float) -> None:
        if not self.commander.gps_ok(now):
            return
        pos, vel = self.commander.body.pos, self.commander.body.vel
        self._pack_v2(mavlink.MAVLink_local_position_ned_message,
                      self.time_boot_ms(now), pos[0], pos[1], pos[2], vel[0], vel[1], vel[2])

    def _send_attitude_quaternion(self, now: float) -> None:
        body = self.commander.body
        w, x, y, z = body.quaternion()
        roll_rate, pitch_rate, yaw_rate = body.rates
        self._pack_v2(mavlink.MAVLink_attitude_quaternion_message,
                      self.time_boot_ms(now), w, x, y, z, roll_rate, pitch_rate, yaw_rate, 0.0, 0.0, 0.0, 0.0)

    def _pack_v2(self, cls: type[mavlink.MAVLink_message], *values: float) -> None:
        """Queue one MAVLink 2 packet of `cls`, whose wire order must be its field order (arrays flattened).

        The bytes `self.mav.<name>_send` would make (a test compares them) at a third of the cost, as no
        message object is built: the 50 Hz streams are most of what a fake vehicle costs.
        """
        payload = cls.unpacker.pack(*values).rstrip(b"\0") or b"\0"  # MAVLink 2 drops trailing zeros
        mav = self.mav
        packet = V2_HEADER.pack(0xFD, len(payload), 0, 0, mav.seq, self.sysid, AUTOPILOT_COMPONENT_ID,
                                cls.id & 0xFFFF, cls.id >> 16) + payload
        mav.seq = (mav.seq + 1) & 0xFF
        crc = mavlink.x25crc(packet[1:] + bytes((cls.crc_extra,))).crc
        self._outbox.packets.append(packet + V2_CRC.pack(crc))

    def _send_battery_status(self, now: float) -> None:
        c = self.commander
        bat = c.battery
        cells = [int(bat.cell_voltage * 1000)] * bat.cells + [NO_VOLTAGE] * (10 - bat.cells)
        flying = c.armed and c.landed_state == IN_AIR
        remaining_s = int(bat.remaining * Battery.HOVER_ENDURANCE_S) if flying else 0
        self.mav.battery_status_send(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 0x7FFF, cells,
                                     int(bat.current_a * 100), int(bat.consumed_mah), -1,
                                     round(bat.remaining * 100), remaining_s, c.battery_warning)
