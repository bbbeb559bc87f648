"""The fake fleet flown by the real MAVSDK (4.x native binding, asyncio API) over UDP loopback.

One Mavsdk object holds every vehicle, as the ground station will. Each fault
shows what a MAVSDK user would see from PX4. Ports come from `free_udp_ports`, so
these never clash with a real SITL or with each other.
"""

import asyncio
import contextlib
import math
import os
import time

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError, ActionResult
from mavsdk.asyncio.plugins.offboard import OffboardAsync, OffboardError, OffboardResult, PositionNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

from clipswarm_gcs.px4 import FlightMode as Px4Mode
from clipswarm_gcs.sitl.fake.faults import Faults
from clipswarm_gcs.sitl.fake.fleet import FakeFleet, VehicleSpec, free_udp_ports

pytestmark = pytest.mark.flight

FAST = {"MIS_TAKEOFF_ALT": 3.0, "MPC_TKO_SPEED": 3.0, "MPC_Z_VEL_MAX_DN": 3.0, "MPC_LAND_SPEED": 2.5,
        "MPC_LAND_ALT2": 2.0, "MPC_XY_P": 1.5}


def _open_sockets() -> int:
    fds = os.listdir("/proc/self/fd")
    return sum(1 for fd in fds if _is_socket(fd))


def _is_socket(fd: str) -> bool:
    with contextlib.suppress(OSError):
        return os.readlink(f"/proc/self/fd/{fd}").startswith("socket:")
    return False


@pytest.fixture(autouse=True)
def no_sockets_left_behind():
    before = _open_sockets()
    yield
    for _ in range(50):  # MAVSDK closes its sockets on its own threads
        if _open_sockets() <= before:
            break
        time.sleep(0.1)
    assert _open_sockets() <= before


class Drone:
    """One MAVSDK system and its plugins."""

    def __init__(self, sysid: int, system) -> None:
        self.sysid = sysid
        self.system = system
        self.action = ActionAsync(system)
        self.telemetry = TelemetryAsync(system)
        self.offboard = OffboardAsync(system)

    async def position(self) -> tuple[float, float, float]:
        p = (await self.telemetry.position_velocity_ned()).position
        return p.north_m, p.east_m, p.down_m

    async def wait_healthy(self) -> None:
        async def healthy():
            h = await self.telemetry.health()
            return h.is_global_position_ok and h.is_local_position_ok and h.is_home_position_ok
        await until(healthy, 10)

    async def arm(self) -> None:
        """Arm, retrying once: PX4 may refuse just as health turns good."""
        try:
            await self.action.arm()
        except ActionError:
            await asyncio.sleep(0.5)
            await self.action.arm()

    async def take_off(self) -> None:
        await self.arm()
        await self.action.takeoff()
        await until(lambda: self._higher_than(FAST["MIS_TAKEOFF_ALT"] - 0.2), 10)

    async def _higher_than(self, height: float) -> bool:
        return -(await self.position())[2] > height

    async def start_offboard_here(self) -> None:
        north, east, down = await self.position()
        await self.offboard.set_position_ned(PositionNedYaw(north, east, down, 0.0))
        await self.offboard.start()
        await until(lambda: self.mode_is(FlightMode.OFFBOARD), 5)

    async def mode_is(self, mode: FlightMode) -> bool:
        return await self.telemetry.flight_mode() == mode

    async def land_and_disarm(self) -> None:
        await self.action.land()
        await until(lambda: self._landed(), 20)
        if await self.telemetry.armed():
            await self.action.disarm()
        await until(lambda: self._disarmed(), 5)

    async def _landed(self) -> bool:
        return not await self.telemetry.in_air()

    async def _disarmed(self) -> bool:
        return not await self.telemetry.armed()


async def until(condition, timeout: float, every: float = 0.1) -> None:
    deadline = time.monotonic() + timeout
    while not await condition():
        assert time.monotonic() < deadline, f"not reached within {timeout} s"
        await asyncio.sleep(every)


@contextlib.asynccontextmanager
async def flying(specs: list[VehicleSpec], seed: int = 0):
    """The fleet and one Mavsdk connected to all of it; yields (fleet, {sysid: Drone})."""
    async with FakeFleet(specs, seed=seed) as fleet:
        async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as mavsdk:
            for port in sorted({s.gcs_port for s in specs}):
                await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            drones: dict[int, Drone] = {}

            async def all_found() -> bool:
                for system in await mavsdk.get_systems():
                    if await system.has_autopilot():
                        sysid = await system.get_system_id()
                        drones.setdefault(sysid, Drone(sysid, system))
                return len(drones) == len(specs)

            await until(all_found, 10)
            yield fleet, drones


def one(faults: Faults = Faults(), **params: float) -> list[VehicleSpec]:
    return [VehicleSpec(sysid=1, gcs_port=free_udp_ports(1)[0], faults=faults, params=FAST | params)]


@pytest.mark.timeout(90)
@pytest.mark.parametrize("layout", ["port_per_vehicle", "single_port"])
def test_three_vehicles_from_one_mavsdk_fly_to_their_points(layout):
    ports = free_udp_ports(3) if layout == "port_per_vehicle" else free_udp_ports(1) * 3
    specs = [VehicleSpec(sysid=i + 1, gcs_port=port, home_offset_m=(0.0, 3.0 * i), params=FAST)
             for i, port in enumerate(ports)]
    goals = {1: (4.0, 1.0, -4.0), 2: (-2.0, 3.0, -5.0), 3: (1.0, -4.0, -3.5)}

    async def scenario():
        async with flying(specs) as (fleet, drones):
            assert sorted(drones) == [1, 2, 3]
            await asyncio.gather(*(d.wait_healthy() for d in drones.values()))
            for d in drones.values():
                await d.action.set_takeoff_altitude(FAST["MIS_TAKEOFF_ALT"])
            await asyncio.gather(*(d.take_off() for d in drones.values()))
            await asyncio.gather(*(d.start_offboard_here() for d in drones.values()))
            for sysid, d in drones.items():
                await d.offboard.set_position_ned(PositionNedYaw(*goals[sysid], 90.0))

            async def arrived(d: Drone) -> bool:
                return math.dist(await d.position(), goals[d.sysid]) < 0.3

            for d in drones.values():
                await until(lambda d=d: arrived(d), 20)
            for sysid, d in drones.items():  # each vehicle flew in its own frame, not the others' (3 m apart)
                # the body a moment after its telemetry arrived, still settling: within 0.5 m, not 3
                assert math.dist(tuple(fleet.vehicle(sysid).commander.body.pos), goals[sysid]) < 0.5
            await asyncio.gather(*(d.offboard.stop() for d in drones.values()))
            await asyncio.gather(*(d.land_and_disarm() for d in drones.values()))
            assert all(not v.commander.armed and v.commander.body.on_ground for v in fleet.vehicles.values())

    asyncio.run(scenario())


@pytest.mark.timeout(30)
def test_refused_arming_comes_back_as_command_denied():
    async def scenario():
        async with flying(one(Faults(refuse_arming=True))) as (_, drones):
            drone = drones[1]
            await drone.wait_healthy()
            assert not (await drone.telemetry.health()).is_armable
            with pytest.raises(ActionError) as denied:
                await drone.action.arm()
            assert denied.value.result == ActionResult.COMMAND_DENIED
            assert not await drone.telemetry.armed()

    asyncio.run(scenario())


@pytest.mark.timeout(30)
def test_refused_offboard_comes_back_as_command_denied():
    async def scenario():
        async with flying(one(Faults(refuse_offboard=True))) as (_, drones):
            drone = drones[1]
            await drone.wait_healthy()
            await drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -2.0, 0.0))
            with pytest.raises(OffboardError) as denied:
                await drone.offboard.start()
            assert denied.value.result == OffboardResult.COMMAND_DENIED

    asyncio.run(scenario())


@pytest.mark.timeout(30)
def test_arming_in_offboard_needs_the_setpoint_stream():
    async def scenario():
        async with flying(one()) as (fleet, drones):
            drone = drones[1]
            await drone.wait_healthy()
            fleet.vehicle(1).commander.set_mode(Px4Mode.OFFBOARD, fleet.now())  # e.g. by another GCS, no stream
            with pytest.raises(ActionError) as denied:
                await drone.action.arm()
            assert denied.value.result == ActionResult.COMMAND_DENIED
            await drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -2.0, 0.0))
            await drone.offboard.start()  # MAVSDK now streams at 20 Hz
            await drone.action.arm()
            await until(lambda: drone._higher_than(1.5), 10)

    asyncio.run(scenario())


async def _in_offboard(drone: Drone) -> tuple[float, float, float]:
    """Take off and hold a point in offboard; returns the point."""
    await drone.wait_healthy()
    await drone.take_off()
    await drone.start_offboard_here()
    goal = (1.0, 0.5, -3.5)
    await drone.offboard.set_position_ned(PositionNedYaw(*goal, 0.0))
    await until(lambda: _near(drone, goal, 0.2), 15)
    return goal


async def _near(drone: Drone, goal, tolerance: float = 0.3) -> bool:
    return math.dist(await drone.position(), goal) < tolerance


async def _modes_seen(drone: Drone, until_mode: FlightMode, timeout: float) -> list[FlightMode]:
    seen: list[FlightMode] = []
    deadline = time.monotonic() + timeout
    while not seen or seen[-1] != until_mode:
        assert time.monotonic() < deadline, f"modes seen {seen}"
        mode = await drone.telemetry.flight_mode()
        if not seen or seen[-1] != mode:
            seen.append(mode)
        await asyncio.sleep(0.1)
    return seen


def _lose_link(fleet: FakeFleet, after: float, for_s: float) -> None:
    t = fleet.now() + after
    fleet.vehicle(1).set_faults(Faults(link_lost_at=t, link_back_at=t + for_s))


@pytest.mark.timeout(60)
def test_offboard_loss_holds_then_lands_with_land_action():
    async def scenario():
        async with flying(one(COM_OBL_RC_ACT=4, COM_FAIL_ACT_T=3.0)) as (fleet, drones):
            drone = drones[1]
            await _in_offboard(drone)
            _lose_link(fleet, 0.2, 2.0)  # setpoints stop arriving; telemetry back before the 3 s hold ends
            seen = await _modes_seen(drone, FlightMode.LAND, 15)
            assert FlightMode.HOLD in seen and seen.index(FlightMode.HOLD) < seen.index(FlightMode.LAND)
            assert await drone.telemetry.in_air()
            await until(drone._landed, 20)
            await until(drone._disarmed, 5)  # PX4 disarms after landing by itself

    asyncio.run(scenario())


@pytest.mark.timeout(60)
def test_offboard_loss_by_default_switches_to_position_mode_and_holds():
    async def scenario():
        async with flying(one()) as (fleet, drones):
            drone = drones[1]
            goal = await _in_offboard(drone)
            _lose_link(fleet, 0.2, 2.0)
            seen = await _modes_seen(drone, FlightMode.POSCTL, 15)
            assert FlightMode.LAND not in seen
            await asyncio.sleep(2.0)
            assert await drone.mode_is(FlightMode.POSCTL) and await drone.telemetry.in_air()
            assert await _near(drone, goal, 0.5)

    asyncio.run(scenario())


@pytest.mark.timeout(60)
def test_lost_link_disconnects_and_reconnects_when_back():
    """The link is lost until MAVSDK says so (its heartbeat timeout, 3 s), then back until it says so."""
    async def scenario():
        async with flying(one()) as (fleet, drones):
            drone = drones[1]
            await drone.wait_healthy()
            assert await _connected(drone, True)
            lost = fleet.now()
            fleet.vehicle(1).set_faults(Faults(link_lost_at=lost))
            await until(lambda: _connected(drone, False), 20)
            fleet.vehicle(1).set_faults(Faults(link_lost_at=lost, link_back_at=fleet.now()))
            await until(lambda: _connected(drone, True), 20)
            await drone.arm()  # and it answers again

    asyncio.run(scenario())


async def _connected(drone: Drone, state: bool) -> bool:
    return await drone.system.is_connected() == state


@pytest.mark.timeout(60)
def test_packet_loss_slows_but_does_not_stop_a_flight():
    async def scenario():
        async with flying(one(Faults(packet_loss_pct=20)), seed=3) as (fleet, drones):
            drone = drones[1]
            await drone.wait_healthy()
            for attempt in range(3):  # a command may still time out now and then, as over a bad radio
                try:
                    await drone.action.arm()
                    break
                except ActionError as err:
                    assert err.result in (ActionResult.TIMEOUT, ActionResult.COMMAND_DENIED), err
            for attempt in range(3):
                try:
                    await drone.action.takeoff()
                    break
                except ActionError as err:
                    assert err.result == ActionResult.TIMEOUT, err
            await until(lambda: drone._higher_than(2.5), 10)
            counters = fleet.vehicle(1).counters
            assert 0.1 < counters.dropped_out / (counters.sent + counters.dropped_out) < 0.3

    asyncio.run(scenario())


@pytest.mark.timeout(40)
def test_slow_acks_make_mavsdk_resend_and_too_slow_ones_time_out_though_the_command_acted():
    async def scenario():
        async with flying(one(Faults(ack_delay_s=1.0))) as (fleet, drones):
            drone = drones[1]
            await drone.wait_healthy()
            # MAVSDK resends after 0.5 s and gives up after 1.5 s: the ACK of the first try, 1 s late,
            # comes half a second after the first resend and half a second before MAVSDK would give up
            await drone.action.arm()
            assert fleet.vehicle(1).counters.commands >= 2
            await drone.action.disarm()
            await asyncio.sleep(2.0)  # late ACKs of the resent disarms would answer the next arm
            fleet.vehicle(1).set_faults(Faults(ack_delay_s=4.0))
            with pytest.raises(ActionError) as late:
                await drone.action.arm()
            assert late.value.result == ActionResult.TIMEOUT
            await until(drone.telemetry.armed, 5)

    asyncio.run(scenario())


@pytest.mark.timeout(30)
def test_gps_loss_drops_position_health_and_arming_is_denied():
    async def scenario():
        async with flying(one()) as (fleet, drones):
            drone = drones[1]
            await drone.wait_healthy()
            fleet.vehicle(1).set_faults(Faults(gps_lost_at=fleet.now()))

            async def gps_gone() -> bool:
                h = await drone.telemetry.health()
                return not h.is_global_position_ok and not h.is_local_position_ok and not h.is_armable
            await until(gps_gone, 5)
            with pytest.raises(ActionError) as denied:
                await drone.action.arm()
            assert denied.value.result == ActionResult.COMMAND_DENIED

    asyncio.run(scenario())


@pytest.mark.timeout(30)
def test_critical_battery_is_reported_and_arming_is_denied():
    async def scenario():
        async with flying(one(Faults(battery_pct=6.0))) as (_, drones):
            drone = drones[1]
            await drone.wait_healthy()

            async def battery_seen() -> bool:
                return round((await drone.telemetry.battery()).remaining_percent) == 6
            await until(battery_seen, 5)
            with pytest.raises(ActionError) as denied:
                await drone.action.arm()
            assert denied.value.result == ActionResult.COMMAND_DENIED

    asyncio.run(scenario())
