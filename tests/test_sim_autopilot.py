"""One fake PX4 on MAVLink, driven with encoded packets and explicit times (no sockets).

What a ground station sees from it: telemetry content and rates, command ACKs
as PX4 gives them, the parameter protocol, and the answers to bad input.
"""

import math
import struct
from collections import Counter

import pytest
from pymavlink.dialects.v20 import common as mavlink

from clipswarm_gcs.frames import GeoPoint, project
from clipswarm_gcs.px4 import (ONBOARD_STREAM_RATES_HZ, FlightMode, MainMode, actuators_to_rgb, decode_custom_mode,
                               rgb_to_actuators)
from clipswarm_gcs.sitl.fake.autopilot import FakeAutopilot
from clipswarm_gcs.sitl.fake.faults import Faults

pytestmark = pytest.mark.timeout(30)

M = mavlink
BOOT = GeoPoint(47.397742, 8.545594, 488.0)
POS_ONLY = 0x9F8  # MAVSDK's type_mask for position + yaw


class Gcs:
    """A ground station at sysid 245/190 talking to one FakeAutopilot by hand."""

    def __init__(self, **kwargs) -> None:
        self.t = 0.0
        self.ap = FakeAutopilot(1, BOOT, 0.0, **kwargs)
        self.mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        self.parser = mavlink.MAVLink(None)
        self.inbox: list = []

    def send(self, msg) -> None:
        decoded = self.parser.parse_buffer(msg.pack(self.mav))
        self.ap.receive(decoded[0], self.t)

    def run(self, seconds: float, setpoint=None) -> list:
        """Advance at 100 Hz; returns what the vehicle sent meanwhile."""
        got = []
        for i in range(round(seconds / 0.01)):
            self.t = round(self.t + 0.01, 6)
            if setpoint is not None and i % 5 == 0:
                self.send(setpoint)
            for packet in self.ap.poll(self.t):
                got.extend(self.parser.parse_buffer(packet) or [])
        self.inbox.extend(got)
        return got

    def command(self, command: int, *params: float, target=(1, 1)):
        p = list(params) + [math.nan] * (7 - len(params))
        self.send(self.mav.command_long_encode(*target, command, 0, *p))
        return [m for m in self.run(0.02) if m.get_type() == "COMMAND_ACK" and m.command == command]

    def result(self, command: int, *params: float) -> int:
        acks = self.command(command, *params)
        assert len(acks) == 1, acks
        assert (acks[0].target_system, acks[0].target_component) == (245, 190)
        return acks[0].result

    def texts(self) -> list[str]:
        return [m.text for m in self.inbox if m.get_type() == "STATUSTEXT"]

    def last(self, kind: str):
        return [m for m in self.inbox if m.get_type() == kind][-1]

    def setpoint(self, x=0.0, y=0.0, z=-5.0, mask=POS_ONLY, frame=M.MAV_FRAME_LOCAL_NED, target=1, **fields):
        values = dict(vx=0.0, vy=0.0, vz=0.0, afx=0.0, afy=0.0, afz=0.0, yaw=0.0, yaw_rate=0.0) | fields
        return self.mav.set_position_target_local_ned_encode(0, target, 1, frame, mask, x, y, z, **values)


def test_streams_what_px4_streams_at_its_rates_in_mavlink2():
    gcs = Gcs()
    counts = Counter(m.get_type() for m in gcs.run(10.0))
    for name, hz in ONBOARD_STREAM_RATES_HZ.items():
        assert counts[name] == pytest.approx(10 * hz, abs=1), name
    packet = gcs.ap.poll(gcs.t + 0.1)[0]
    assert packet[0] == 0xFD  # MAVLink 2
    assert packet[5:7] == bytes([1, 1])  # sysid 1, component 1


def test_hand_packed_telemetry_is_byte_for_byte_what_pymavlink_packs():
    gcs = Gcs()
    ap = gcs.ap
    ap.commander.body.pos = [1.5, -2.25, -3.0]
    ap.commander.body.vel = [0.5, 0.0, -0.125]
    reference = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    for send, encode in ((ap._send_global_position_int, reference.global_position_int_encode),
                         (ap._send_local_position_ned, reference.local_position_ned_encode),
                         (ap._send_attitude_quaternion, reference.attitude_quaternion_encode)):
        reference.seq = ap.mav.seq
        send(1.0)
        packet = ap._outbox.packets.pop()
        decoded = gcs.parser.parse_buffer(packet)[0]
        fields = [getattr(decoded, name) for name in decoded.get_fieldnames()]
        assert encode(*fields).pack(reference) == packet


def test_heartbeat_says_px4_quadrotor_with_custom_mode_and_armed_flag():
    gcs = Gcs()
    gcs.run(1.1)
    hb = gcs.last("HEARTBEAT")
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4)
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert FlightMode.from_custom_mode(hb.custom_mode) is FlightMode.HOLD
    assert gcs.result(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    gcs.run(1.0)
    hb = gcs.last("HEARTBEAT")
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == M.MAV_STATE_ACTIVE


def test_global_and_local_position_agree():
    gcs = Gcs(params={"MIS_TAKEOFF_ALT": 4.0})
    gcs.result(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    gcs.result(M.MAV_CMD_NAV_TAKEOFF)
    gcs.run(5.0)
    gcs.send(gcs.setpoint(6.0, -3.0, -4.0))
    gcs.run(0.5, gcs.setpoint(6.0, -3.0, -4.0))
    gcs.result(M.MAV_CMD_DO_SET_MODE, 1, MainMode.OFFBOARD)
    gcs.run(15.0, gcs.setpoint(6.0, -3.0, -4.0))
    local, glob, home = gcs.last("LOCAL_POSITION_NED"), gcs.last("GLOBAL_POSITION_INT"), gcs.last("HOME_POSITION")
    north, east = project(BOOT.lat, BOOT.lon, glob.lat / 1e7, glob.lon / 1e7)
    assert north == pytest.approx(local.x, abs=0.02) and east == pytest.approx(local.y, abs=0.02)
    assert glob.alt / 1000 == pytest.approx(BOOT.alt - local.z, abs=0.01)
    assert glob.relative_alt / 1000 == pytest.approx(4.0, abs=0.3)  # it wanders, as PX4 SITL hovers
    assert (home.latitude, home.longitude) == (round(BOOT.lat * 1e7), round(BOOT.lon * 1e7))
    assert math.dist((local.x, local.y, local.z), (6.0, -3.0, -4.0)) < 1.0  # there, give or take its wander


def test_takeoff_with_altitude_in_param7_is_amsl():
    gcs = Gcs()
    gcs.result(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert gcs.result(M.MAV_CMD_NAV_TAKEOFF, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan,
                      BOOT.alt + 7.0) == M.MAV_RESULT_ACCEPTED
    gcs.run(8.0)
    assert gcs.last("LOCAL_POSITION_NED").z == pytest.approx(-7.0, abs=0.15)


def test_takeoff_below_mis_takeoff_alt_climbs_to_it_as_px4():
    gcs = Gcs(params={"MIS_TAKEOFF_ALT": 3.0})
    gcs.result(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    gcs.result(M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6, 2.0)  # 2 m AMSL: what MAVSDK sends before it knows PX4
    gcs.run(5.0)
    assert gcs.last("LOCAL_POSITION_NED").z == pytest.approx(-3.0, abs=0.15)
    assert "Using minimum takeoff altitude: 3.00 m" in gcs.texts()


def test_set_message_interval_changes_disables_and_restores_a_stream():
    gcs = Gcs()
    lpn = M.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    assert gcs.result(M.MAV_CMD_SET_MESSAGE_INTERVAL, lpn, 100_000) == M.MAV_RESULT_ACCEPTED
    assert Counter(m.get_type() for m in gcs.run(5.0))["LOCAL_POSITION_NED"] == pytest.approx(50, abs=1)
    assert gcs.result(M.MAV_CMD_SET_MESSAGE_INTERVAL, lpn, -1) == M.MAV_RESULT_ACCEPTED
    assert Counter(m.get_type() for m in gcs.run(2.0))["LOCAL_POSITION_NED"] == 0
    assert gcs.result(M.MAV_CMD_SET_MESSAGE_INTERVAL, lpn, 0) == M.MAV_RESULT_ACCEPTED
    assert Counter(m.get_type() for m in gcs.run(2.0))["LOCAL_POSITION_NED"] == pytest.approx(60, abs=1)
    assert gcs.result(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD, 100_000) == M.MAV_RESULT_FAILED


def test_request_message_sends_it_once_and_denies_what_it_lacks():
    gcs = Gcs()
    assert gcs.result(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
    version = gcs.last("AUTOPILOT_VERSION")
    assert version.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert version.capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert gcs.result(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION) == M.MAV_RESULT_ACCEPTED
    assert gcs.result(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_VFR_HUD) == M.MAV_RESULT_DENIED
    assert gcs.result(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == M.MAV_RESULT_ACCEPTED


def test_commands_for_another_system_or_component_are_ignored_without_ack():
    gcs = Gcs()
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=(2, 1)) == []
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=(1, 100)) == []
    assert not gcs.ap.commander.armed
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=(0, 0))[0].result == M.MAV_RESULT_ACCEPTED


def test_unknown_commands_are_unsupported():
    gcs = Gcs()
    assert gcs.result(M.MAV_CMD_DO_SET_SERVO, 1, 1500) == M.MAV_RESULT_UNSUPPORTED
    assert gcs.result(31999) == M.MAV_RESULT_UNSUPPORTED


def test_set_actuator_is_the_light_rgb_on_actuator_set_outputs_1_to_3():
    gcs = Gcs()
    assert gcs.ap.light is None
    assert gcs.result(M.MAV_CMD_DO_SET_ACTUATOR, *rgb_to_actuators((255, 0, 128)), math.nan, math.nan, math.nan,
                      0.0) == M.MAV_RESULT_ACCEPTED
    assert gcs.ap.light == (255, 0, 128)
    # as PX4: another set's index changes nothing (and is still accepted); NaN is the disarmed value, off
    assert gcs.result(M.MAV_CMD_DO_SET_ACTUATOR, 1.0, 1.0, 1.0, math.nan, math.nan, math.nan, 1.0) == M.MAV_RESULT_ACCEPTED
    assert gcs.ap.light == (255, 0, 128)
    assert gcs.result(M.MAV_CMD_DO_SET_ACTUATOR, 1.0, math.nan, -1.0, math.nan, math.nan, math.nan, 0.0) == M.MAV_RESULT_ACCEPTED
    assert gcs.ap.light == (255, 0, 0)
    for c in (0, 1, 127, 128, 254, 255):  # every channel value survives the trip through -1..1
        assert actuators_to_rgb(rgb_to_actuators((c, c, c))) == (c, c, c)


def test_out_of_range_arm_parameter_gets_a_statustext_and_no_ack_as_px4():
    gcs = Gcs()
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 5) == []
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, math.nan) == []
    assert "Unsupported ARM_DISARM param: 5.000" in gcs.texts()
    assert not gcs.ap.commander.armed


def test_refused_arming_is_temporarily_rejected_and_clears_the_prearm_bit():
    gcs = Gcs(faults=Faults(refuse_arming=True))
    gcs.run(0.5)
    status = gcs.last("SYS_STATUS")
    assert status.onboard_control_sensors_present & M.MAV_SYS_STATUS_PREARM_CHECK
    assert not status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    assert gcs.result(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_TEMPORARILY_REJECTED


def test_gps_loss_drops_the_gps_health_bit_and_stops_the_position_streams():
    gcs = Gcs(faults=Faults(gps_lost_at=1.0, gps_back_at=2.0))
    gcs.run(0.5)
    assert gcs.last("SYS_STATUS").onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS
    gcs.run(0.5)
    lost = Counter(m.get_type() for m in gcs.run(0.95))
    assert not gcs.last("SYS_STATUS").onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS
    assert lost["LOCAL_POSITION_NED"] == lost["GLOBAL_POSITION_INT"] == 0 and lost["ATTITUDE_QUATERNION"] > 0
    back = Counter(m.get_type() for m in gcs.run(1.0))
    assert gcs.last("SYS_STATUS").onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS
    assert back["LOCAL_POSITION_NED"] > 0


def test_low_battery_is_reported():
    gcs = Gcs(faults=Faults(battery_pct=12.0))
    gcs.run(2.1)
    battery = gcs.last("BATTERY_STATUS")
    assert battery.battery_remaining == 12 and battery.charge_state == M.MAV_BATTERY_CHARGE_STATE_LOW
    assert sum(v for v in battery.voltages if v != 0xFFFF) / 1000 == pytest.approx(4 * (3.5 + 0.7 * 0.12), abs=0.01)


def test_do_set_mode_quirks_as_px4():
    gcs = Gcs()
    custom = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert gcs.result(M.MAV_CMD_DO_SET_MODE, custom, MainMode.AUTO, 99) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert gcs.result(M.MAV_CMD_DO_SET_MODE, custom, 42) == M.MAV_RESULT_ACCEPTED  # unknown main mode: no change
    assert gcs.ap.commander.mode is FlightMode.HOLD
    assert gcs.result(M.MAV_CMD_DO_SET_MODE, custom, MainMode.AUTO, 5) == M.MAV_RESULT_ACCEPTED
    gcs.run(1.0)
    assert decode_custom_mode(gcs.last("HEARTBEAT").custom_mode) == (MainMode.AUTO, 5)


def _offboard_rejected(gcs: Gcs) -> bool:
    gcs.result(M.MAV_CMD_DO_SET_MODE, 1, MainMode.OFFBOARD)
    return gcs.result(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_TEMPORARILY_REJECTED


@pytest.mark.parametrize("case", ["frame", "all_ignored", "force", "other_sysid", "non_finite"])
def test_bad_setpoints_are_dropped_and_do_not_count_as_offboard_signal(case):
    gcs = Gcs()
    bad = {
        "frame": gcs.setpoint(frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT),
        "all_ignored": gcs.setpoint(mask=0xFFF),
        "force": gcs.setpoint(mask=0xE3F | M.POSITION_TARGET_TYPEMASK_FORCE_SET, afx=1.0),
        "other_sysid": gcs.setpoint(target=2),
        "non_finite": gcs.setpoint(math.nan, math.inf, -math.inf),
    }[case]
    gcs.run(1.0, bad)
    assert gcs.ap.counters.setpoints == 0
    assert _offboard_rejected(gcs)
    if case != "other_sysid":
        assert any(t.startswith("SET_POSITION_TARGET_LOCAL_NED") for t in gcs.texts())
    gcs.run(1.0)  # still alive and talking
    assert gcs.last("HEARTBEAT")


def test_partly_non_finite_setpoints_control_only_the_finite_axes():
    gcs = Gcs()
    gcs.run(1.0, gcs.setpoint(math.nan, 2.0, 0.0))
    assert gcs.ap.counters.setpoints > 0 and not _offboard_rejected(gcs)


def test_body_frame_velocity_is_rotated_by_yaw():
    gcs = Gcs()
    gcs.ap.commander.body.yaw = math.pi / 2
    gcs.send(gcs.setpoint(mask=0xDC7, frame=M.MAV_FRAME_BODY_NED, vx=1.0))  # velocity only
    target = gcs.ap.commander.last_setpoint
    assert target.velocity[0] == pytest.approx(0.0, abs=1e-9) and target.velocity[1] == pytest.approx(1.0)


def test_param_protocol_for_float_and_bytewise_int_params():
    gcs = Gcs()
    gcs.send(gcs.mav.param_request_read_encode(1, 1, b"MIS_TAKEOFF_ALT", -1))
    gcs.run(0.02)
    value = gcs.last("PARAM_VALUE")
    assert (value.param_id, value.param_value, value.param_type) == ("MIS_TAKEOFF_ALT", 2.5, M.MAV_PARAM_TYPE_REAL32)
    gcs.send(gcs.mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 7.3, M.MAV_PARAM_TYPE_REAL32))
    gcs.run(0.02)
    assert gcs.last("PARAM_VALUE").param_value == pytest.approx(7.3)
    as_float = struct.unpack("<f", struct.pack("<i", 4))[0]
    gcs.send(gcs.mav.param_set_encode(1, 1, b"COM_OBL_RC_ACT", as_float, M.MAV_PARAM_TYPE_INT32))
    gcs.run(0.02)
    reply = gcs.last("PARAM_VALUE")
    assert reply.param_id == "COM_OBL_RC_ACT" and struct.unpack("<i", struct.pack("<f", reply.param_value))[0] == 4
    assert gcs.ap.params.int("COM_OBL_RC_ACT") == 4


def test_param_list_and_bad_param_requests():
    gcs = Gcs()
    gcs.send(gcs.mav.param_request_list_encode(1, 1))
    values = [m for m in gcs.run(0.02) if m.get_type() == "PARAM_VALUE"]
    assert len(values) == values[0].param_count == len(gcs.ap.params.names)
    assert [v.param_index for v in values] == list(range(len(values)))
    gcs.send(gcs.mav.param_request_read_encode(1, 1, b"NO_SUCH_PARAM", -1))
    gcs.send(gcs.mav.param_set_encode(1, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32))
    gcs.send(gcs.mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 3.0, M.MAV_PARAM_TYPE_INT32))
    gcs.send(gcs.mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", math.nan, M.MAV_PARAM_TYPE_REAL32))
    assert not [m for m in gcs.run(0.02) if m.get_type() == "PARAM_VALUE"]
    assert gcs.ap.params["MIS_TAKEOFF_ALT"] == 2.5
    assert any("unknown param" in t for t in gcs.texts()) and any("type mismatch" in t for t in gcs.texts())


def test_slow_acks_arrive_late_but_the_command_acts_at_once():
    gcs = Gcs(faults=Faults(ack_delay_s=1.5))
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == []
    assert gcs.ap.commander.armed
    late = [m for m in gcs.run(1.6) if m.get_type() == "COMMAND_ACK"]
    assert [a.result for a in late] == [M.MAV_RESULT_ACCEPTED]


def test_link_loss_silences_both_ways_then_recovers():
    gcs = Gcs(faults=Faults(link_lost_at=1.0, link_back_at=3.0))
    gcs.run(1.0)
    assert gcs.run(0.5) == []
    gcs.send(gcs.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    assert gcs.run(1.4) == []
    assert not gcs.ap.commander.armed  # the command never arrived
    assert any(m.get_type() == "HEARTBEAT" for m in gcs.run(1.2))


def test_packet_loss_drops_about_that_share_and_repeats_with_the_seed():
    def sent(seed: int) -> list[int]:
        gcs = Gcs(faults=Faults(packet_loss_pct=25), seed=seed)
        got = gcs.run(10.0)
        return [m.get_seq() for m in got]

    first = sent(1)
    gcs = Gcs(faults=Faults(packet_loss_pct=25), seed=1)
    gcs.run(10.0)
    lost = gcs.ap.counters.dropped_out / (gcs.ap.counters.dropped_out + gcs.ap.counters.sent)
    assert 0.2 < lost < 0.3
    assert first == sent(1) and first != sent(2)


def test_ping_and_timesync_requests_are_answered():
    gcs = Gcs()
    gcs.send(gcs.mav.ping_encode(123, 7, 0, 0))
    gcs.send(gcs.mav.timesync_encode(0, 555))
    got = gcs.run(0.02)
    ping = [m for m in got if m.get_type() == "PING"][0]
    assert (ping.seq, ping.target_system, ping.target_component) == (7, 245, 190)
    assert [m.ts1 for m in got if m.get_type() == "TIMESYNC"] == [555]
