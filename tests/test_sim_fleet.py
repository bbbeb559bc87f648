"""The fleet's sockets and layout, seen from a raw pymavlink ground station on UDP loopback."""

import math
import select
import signal
import socket
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from clipswarm_gcs.px4 import FlightMode
from clipswarm_gcs.sitl.fake.clock import ManualClock
from clipswarm_gcs.sitl.fake.faults import Faults
from clipswarm_gcs.sitl.fake.fleet import FakeFleet, VehicleSpec, free_udp_ports, sitl_specs
from clipswarm_gcs.sitl.section import grid_vehicles

pytestmark = pytest.mark.timeout(30)

M = mavlink


class RawGcs:
    """A UDP socket where the fleet sends, with a pymavlink codec (sysid 245)."""

    def __init__(self, port: int = 0) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
        self.parser = mavlink.MAVLink(None)

    def read(self, seconds: float) -> list:
        got, deadline = [], time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            if select.select([self.sock], [], [], left)[0]:
                got.extend(self.parser.parse_buffer(self.sock.recv(65535)) or [])
        return got

    def read_until(self, done: Callable[[list], bool], timeout: float = 10.0) -> list:
        """What arrives until `done(what arrived)`: waits for messages, not for a time (a loaded machine
        sends them late); fails after `timeout`."""
        got, deadline = [], time.monotonic() + timeout
        while not done(got):
            assert time.monotonic() < deadline, f"not seen within {timeout} s: {[m.get_type() for m in got][-20:]}"
            got.extend(self.read(0.05))
        return got

    def send(self, to: tuple[str, int], msg=None, raw: bytes | None = None) -> None:
        self.sock.sendto(raw if raw is not None else msg.pack(self.mav), to)

    def close(self) -> None:
        self.sock.close()


def heartbeat_in(got: list) -> bool:
    return any(m.get_type() == "HEARTBEAT" for m in got)


def ack_in(got: list) -> bool:
    return any(m.get_type() == "COMMAND_ACK" for m in got)


@pytest.fixture
def gcs():
    g = RawGcs()
    yield g
    g.close()


def test_sitl_layout_follows_px4_conventions():
    specs = sitl_specs(4, spacing_m=5.0)
    assert [s.sysid for s in specs] == [1, 2, 3, 4]
    assert [s.gcs_port for s in specs] == [14540, 14541, 14542, 14543]
    assert [s.bind_port for s in specs] == [14580, 14581, 14582, 14583]
    assert [s.home_offset_m for s in specs] == [(-2.5, -2.5), (-2.5, 2.5), (2.5, -2.5), (2.5, 2.5)]  # centred
    many = sitl_specs(60)  # PX4: instances from 10 on share 14549, so 14540+i never reaches 14580+i
    assert [s.gcs_port for s in many] == [*range(14540, 14549), *[14549] * 51]
    assert [s.bind_port for s in many] == [*range(14580, 14589), *[14589] * 51]  # one socket per sent-to port
    single = sitl_specs(12, single_port=True, port_base=14549)
    assert {s.gcs_port for s in single} == {14549} and {s.bind_port for s in single} == {14580}
    with pytest.raises(ValueError, match="overlap"):
        sitl_specs(4, bind_base=14542)


def test_sitl_fake_and_a_generated_fleet_file_lay_out_the_same_vehicles():
    for count, spacing in ((1, 3.0), (8, 7.5), (12, 3.0), (30, 5.0)):
        specs, vehicles = sitl_specs(count, spacing_m=spacing), grid_vehicles(count, spacing=spacing)
        assert [(s.sysid, f"udpin://127.0.0.1:{s.gcs_port}") for s in specs] == [(v.sysid, v.url) for v in vehicles]
        np.testing.assert_allclose([s.home_offset_m for s in specs], [(v.home.north, v.home.east) for v in vehicles])


def test_vehicle_specs_round_trip_through_json_as_a_fleet_file_would():
    spec = VehicleSpec(sysid=7, gcs_port=24546, home_offset_m=(3.0, -6.0),
                       faults=Faults(link_lost_at=10, link_back_at=20, packet_loss_pct=5), params={"MIS_TAKEOFF_ALT": 4})
    assert VehicleSpec.model_validate_json(spec.model_dump_json()) == spec
    with pytest.raises(ValueError, match="unknown PX4 parameter"):
        VehicleSpec(sysid=1, gcs_port=1, params={"NOT_A_PARAM": 1})


def test_each_vehicle_streams_to_its_port_from_its_own_socket():
    gcs_a, gcs_b = RawGcs(), RawGcs()
    try:
        specs = [VehicleSpec(sysid=1, gcs_port=gcs_a.port), VehicleSpec(sysid=2, gcs_port=gcs_b.port)]
        with FakeFleet(specs) as fleet:
            a, b = gcs_a.read_until(heartbeat_in), gcs_b.read_until(heartbeat_in)
            assert {m.get_srcSystem() for m in a} == {1} and {m.get_srcSystem() for m in b} == {2}
            assert Counter(m.get_type() for m in a)["HEARTBEAT"] >= 1
            assert len({e.bind for e in fleet.endpoints}) == 2
    finally:
        gcs_a.close()
        gcs_b.close()


def test_single_port_vehicles_share_a_socket_and_commands_reach_only_their_target(gcs):
    specs = [VehicleSpec(sysid=i, gcs_port=gcs.port, home_offset_m=(0.0, 3.0 * i)) for i in (1, 2, 3)]
    with FakeFleet(specs) as fleet:
        vehicle = fleet.endpoints[0].bind
        assert {e.bind for e in fleet.endpoints} == {vehicle}
        gcs.send(vehicle, gcs.mav.command_long_encode(2, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        got = gcs.read_until(lambda got: ack_in(got) and {m.get_srcSystem() for m in got} == {1, 2, 3})
        acks = [m for m in got + gcs.read(0.3) if m.get_type() == "COMMAND_ACK"]
        assert [(a.get_srcSystem(), a.result) for a in acks] == [(2, M.MAV_RESULT_ACCEPTED)]
        assert {m.get_srcSystem() for m in got} == {1, 2, 3}
        assert [fleet.vehicle(i).commander.armed for i in (1, 2, 3)] == [False, True, False]


def test_garbage_and_bad_commands_get_px4_answers_and_the_fleet_keeps_flying(gcs):
    with FakeFleet([VehicleSpec(sysid=1, gcs_port=gcs.port)]) as fleet:
        vehicle = fleet.endpoints[0].bind
        gcs.send(vehicle, raw=b"\xfd\x09garbage that is not mavlink" * 10)
        gcs.send(vehicle, raw=b"")
        good = gcs.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(gcs.mav)
        gcs.send(vehicle, raw=good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]]))  # bad CRC
        gcs.send(vehicle, gcs.mav.command_long_encode(9, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
        gcs.send(vehicle, gcs.mav.command_long_encode(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0))
        gcs.send(vehicle, gcs.mav.set_position_target_local_ned_encode(
            0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0x9F8, math.nan, 1e30, -math.inf, 0, 0, 0, 0, 0, 0, 0, 0))
        acks = [m for m in gcs.read_until(ack_in) + gcs.read(0.3) if m.get_type() == "COMMAND_ACK"]
        assert [(a.command, a.result) for a in acks] == [(31999, M.MAV_RESULT_UNSUPPORTED)]
        assert not fleet.vehicle(1).commander.armed and fleet.stats.errors == 0
        gcs.send(vehicle, raw=good)
        acks = [m for m in gcs.read_until(ack_in) if m.get_type() == "COMMAND_ACK"]
        assert [(a.command, a.result) for a in acks] == [(M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_RESULT_ACCEPTED)]


def test_fault_times_count_from_fleet_start_on_the_injected_clock(gcs):
    clock = ManualClock(1000.0)
    specs = [VehicleSpec(sysid=1, gcs_port=gcs.port, faults=Faults(link_lost_at=5.0))]
    with FakeFleet(specs, clock=clock) as fleet:
        clock.advance(1.0)
        assert gcs.read_until(bool)  # fleet time 1 s: talking
        clock.advance(4.0)
        gcs.read(0.1)
        assert fleet.now() == 5.0 and gcs.read(0.5) == []  # fleet time 5 s: link lost


def test_sockets_are_released_so_a_second_fleet_can_bind_the_same_ports(gcs):
    bind = free_udp_ports(1)[0]
    specs = [VehicleSpec(sysid=1, gcs_port=gcs.port, bind_port=bind)]
    for _ in range(2):
        with FakeFleet(specs) as fleet:
            assert fleet.endpoints[0].bind == ("127.0.0.1", bind)
    with FakeFleet(specs):
        with pytest.raises(OSError, match=f"cannot bind UDP 127.0.0.1:{bind}"):
            FakeFleet(specs).start()


def test_cli_starts_the_fleet_prints_its_ports_and_stops_on_ctrl_c(gcs):
    proc = subprocess.Popen(
        [sys.executable, "-c", "from clipswarm_gcs.cli import app; app()", "sitl", "fake", "--count", "2",
         "--single-port", "--port-base", str(gcs.port), "--bind-base", "0", "--fault", "2:refuse_arming=true"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        seen, deadline = set(), time.monotonic() + 15
        while seen != {1, 2} and time.monotonic() < deadline:
            seen |= {m.get_srcSystem() for m in gcs.read(0.2) if m.get_type() == "HEARTBEAT"}
        assert seen == {1, 2}
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert f"udpin://127.0.0.1:{gcs.port}" in out and "refuse_arming=True" in out and "stopped 2" in out
    gcs.read(0.3)
    assert gcs.read(0.5) == []  # nothing is sending any more


def test_mode_names_decode_from_heartbeats(gcs):
    with FakeFleet([VehicleSpec(sysid=1, gcs_port=gcs.port)]) as fleet:
        heartbeat = next(m for m in gcs.read_until(heartbeat_in) if m.get_type() == "HEARTBEAT")
        assert FlightMode.from_custom_mode(heartbeat.custom_mode) is fleet.vehicle(1).commander.mode
