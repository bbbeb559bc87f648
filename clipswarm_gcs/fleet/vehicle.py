"""One vehicle of the fleet: its MAVSDK plugins, the latest telemetry, and its commands.

Telemetry arrives through the asyncio API's subscriptions and is kept as the
latest value of each field (what the fleet manager, watchdog and screen read)
and told to the flight feed sample by sample (the record keeps every one). Commands
wrap the plugins' awaitables with a timeout and turn every failure into one
`CommandFailed` that names the vehicle and MAVSDK's result.
"""

from __future__ import annotations

import asyncio
import json
import math
from collections import deque
from collections.abc import AsyncIterator, Callable, Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from mavsdk.asyncio import System
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync, MavlinkDirectError, MavlinkMessage
from mavsdk.asyncio.plugins.offboard import (AccelerationNed, OffboardAsync, OffboardError, PositionNedYaw,
                                             VelocityNedYaw)
from mavsdk.asyncio.plugins.param import ParamAsync, ParamError
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync, TelemetryError

from clipswarm_gcs.colour import Colour
from clipswarm_gcs.fleet.events import FlightSink
from clipswarm_gcs.fleet.identity import Identity
from clipswarm_gcs.px4 import AUTOPILOT_COMPONENT_ID

STATUS_TEXTS_KEPT = 3
"""Status texts a vehicle's state keeps: enough to say why a command it took did nothing."""
RESEND_UNANSWERED = 2
"""A command that goes unanswered is sent again this many times, while the vehicle is still heard from.
On a lossy link all of MAVSDK's own tries go missing now and then (20 % loss each way: about 5 % of
commands, so a flight of five vehicles lost one in three), and every command sent here asks for a
state (armed, a mode, a parameter value) that the vehicle may already be in: asking again does no
harm."""
UNANSWERED_RESULTS = ("TIMEOUT", "PARAMETER_ERROR")
"""MAVSDK results that mean no answer came. A parameter set (`set_takeoff_altitude`) whose PARAM_VALUE never
came back is reported as PARAMETER_ERROR, not TIMEOUT: at 20 % loss each way it failed a flight's takeoff
once in a few runs of `test_twenty_percent_packet_loss_still_flies_the_show`. A real refusal fails the same
way after the resends."""


class Status(str, Enum):
    """What the ground station is doing with a vehicle (the screen's "state" column, the live view's)."""

    CONNECTING = "connecting"
    CONNECTED = "connected"
    READY = "ready"  # passed preflight
    FAILED = "failed"  # failed preflight
    REFUSED = "refused"  # refused a command
    ARMED = "armed"
    TAKEOFF = "takeoff"
    OFFBOARD = "offboard"
    FOLLOWING = "following"  # the plan, on the setpoint stream
    HOLDING = "holding"
    RETURNING = "returning"  # PX4's return mode
    GOING_HOME = "going home"  # along the plan, after a fault
    LANDING = "landing"
    LANDED = "landed"
    LOST = "lost"  # its link
    FAULTY = "faulty"  # the watchdog found it off track, out of offboard or too close
    DROPPED = "dropped"  # out of the show, which goes on without it

    def __str__(self) -> str:
        return self.value

    @property
    def bad(self) -> bool:
        """A state the screen puts first, in red."""
        return self in (Status.LOST, Status.FAULTY, Status.REFUSED, Status.FAILED, Status.DROPPED)


class CommandFailed(Exception):
    """A vehicle refused a command or did not answer it."""

    def __init__(self, sysid: int, command: str, result: str, unanswered: bool = False) -> None:
        super().__init__(f"vehicle {sysid}: {command} failed ({result})")
        self.sysid = sysid
        self.command = command
        self.result = result
        self.unanswered = unanswered


@dataclass
class VehicleState:
    """The latest of everything a vehicle told us; times are on the mission clock."""

    sysid: int
    name: str
    status: Status = Status.CONNECTING
    connected: bool = False
    armed: bool = False
    landed: str = "UNKNOWN"  # MAVSDK LandedState: ON_GROUND, TAKING_OFF, IN_AIR, LANDING, UNKNOWN
    mode: str = "UNKNOWN"
    ned: tuple[float, float, float] | None = None
    vel: tuple[float, float, float] | None = None
    global_pos: tuple[float, float, float, float] | None = None  # lat, lon, amsl, relative alt
    home: tuple[float, float, float] | None = None  # lat, lon, amsl
    battery_pct: float | None = None
    voltage_v: float | None = None
    local_ok: bool = False
    global_ok: bool = False
    home_ok: bool = False
    armable: bool = False
    last_heard: float = -math.inf
    setpoint: Sequence[float] | None = None  # last one sent, local NED
    error_m: float | None = None  # distance from the last setpoint
    light: Colour | None = None  # the light colour the vehicle last acknowledged (None: never set)
    faults: list[str] = field(default_factory=list)
    status_texts: deque[str] = field(default_factory=lambda: deque(maxlen=STATUS_TEXTS_KEPT))
    """The vehicle's last status texts: what PX4 said of a command it took and did not carry out."""
    identity: Identity = field(default_factory=Identity)
    """Whether one autopilot or two answer as this sysid (`identity.py`)."""

    def link_age(self, now: float) -> float:
        return now - self.last_heard

    def doing(self) -> str:
        """What the vehicle was doing, in one phrase: mode, armed, height over home, climb rate, and what PX4
        last said (a fault line that names a vehicle which did not do as told ends with this)."""
        height = "no position" if self.ned is None else f"{-self.ned[2]:.1f} m up"
        climb = "" if self.vel is None else f", climbing {-self.vel[2]:.2f} m/s"
        said = "; ".join(f'"{t}"' for t in self.status_texts) or "nothing"
        return (f"mode {self.mode}, {'armed' if self.armed else 'disarmed'}, {height}{climb}; "
                f"it last said: {said}")

    @property
    def airborne(self) -> bool:
        return self.landed in ("IN_AIR", "TAKING_OFF", "LANDING")

    @property
    def on_ground(self) -> bool:
        return self.landed == "ON_GROUND"


class Vehicle:
    """A fleet-file vehicle found on its link: the only kind of system the GCS ever commands."""

    def __init__(
        self,
        sysid: int,
        name: str,
        url: str,
        system: System,
        *,
        feed: FlightSink,
        clock: Callable[[], float],
        command_timeout_s: float = 10.0,
    ) -> None:
        self.sysid = sysid
        self.url = url
        self.system = system
        self.state = VehicleState(sysid=sysid, name=name)
        self.action = ActionAsync(system)
        self.telemetry = TelemetryAsync(system)
        self.offboard = OffboardAsync(system)
        self.param = ParamAsync(system)
        self.direct = MavlinkDirectAsync(system)  # COMMAND_LONGs MAVSDK's plugins lack, GLOBAL_POSITION_INT as sent
        # The 20 Hz stream is the hot path: the asyncio wrapper hands every call to a
        # thread (about 135 us of CPU each, measured), while the setpoint call itself is
        # a non-blocking store-and-send in the C library (about 10 us). So the streamer
        # calls the wrapped plugin directly; every waiting command goes through asyncio.
        self._offboard_now = self.offboard._plugin
        self._feed = feed
        self._clock = clock
        self._command_timeout_s = command_timeout_s
        self._tasks: list[asyncio.Task[None]] = []
        self._health_task: asyncio.Task[None] | None = None
        self._direct: list[tuple[Any, Callable[[Any], None]]] = []

    # --- telemetry ------------------------------------------------------------------
    def start_telemetry(self) -> None:
        """Subscribe to every telemetry field the GCS uses.

        The two position streams (most of the traffic: 10-30 Hz per vehicle) are handled
        on MAVSDK's callback thread by the wrapped plugin's callbacks: the asyncio
        generators hand every sample to the loop (a wake-up and a queue per message),
        which with 100 vehicles made MAVSDK drop callbacks and delayed the setpoint
        ticks. The handlers only store the sample and tell the feed (whose sinks buffer
        it thread-safely). Every other field is an asyncio subscription task."""
        tel = self.telemetry
        self._direct = [(tel._plugin.subscribe_position_velocity_ned(lambda pv, _: self._on_ned(pv)),
                         tel._plugin.unsubscribe_position_velocity_ned),
                        (tel._plugin.subscribe_position(lambda pos, _: self._on_position(pos)),
                         tel._plugin.unsubscribe_position)]
        direct = self.direct._plugin
        self._direct.append((direct.subscribe_message("GLOBAL_POSITION_INT", lambda m, _: self._on_global_position(m)),
                             direct.unsubscribe_message))
        feeds: list[tuple[Callable[[], AsyncIterator[Any]], Callable[[Any], None]]] = [
            (tel.subscribe_home, self._on_home),
            (tel.subscribe_battery, self._on_battery),
            (tel.subscribe_flight_mode, self._on_mode),
            (tel.subscribe_armed, self._on_armed),
            (tel.subscribe_landed_state, self._on_landed),
            (tel.subscribe_health, self._on_health),
            (tel.subscribe_status_text, self._on_status_text),
            (self.system.is_connected_state, self._on_link),
        ]
        for subscribe, handler in feeds:
            task = asyncio.create_task(self._pump(subscribe, handler), name=f"vehicle{self.sysid}-{handler.__name__}")
            self._tasks.append(task)
            if handler == self._on_health:
                self._health_task = task
        self.state.connected = True
        self.state.last_heard = self._clock()

    async def set_rates(self, ned_hz: float, gps_hz: float, attitude_hz: float, landed_hz: float) -> list[str]:
        """Ask for telemetry rates (SET_MESSAGE_INTERVAL); returns what the vehicle refused.

        PX4's onboard link sends ~140 messages a second; a large fleet needs far fewer of
        them for a ground station that only tracks positions."""
        refused = []
        for name, call, hz in (("position_velocity_ned", self.telemetry.set_rate_position_velocity_ned, ned_hz),
                               ("position", self.telemetry.set_rate_position, gps_hz),
                               ("attitude", self.telemetry.set_rate_attitude_quaternion, attitude_hz),
                               ("landed_state", self.telemetry.set_rate_landed_state, landed_hz)):
            try:
                await asyncio.wait_for(call(hz), self._command_timeout_s)
            except (TelemetryError, asyncio.TimeoutError) as err:
                refused.append(f"{name} {hz:g} Hz: {getattr(err, 'result', 'timeout')}")
        if refused:
            self._feed.event("rates_refused", sysid=self.sysid, refused=refused)
        return refused

    async def stop_health(self) -> None:
        """Health (SYS_STATUS, 5 Hz) matters before arming; in the air PX4 acts on it itself, and the
        callbacks cost the setpoint stream time in a large fleet."""
        if self._health_task is not None:
            self._health_task.cancel()
            await asyncio.gather(self._health_task, return_exceptions=True)
            self._health_task = None

    async def stop_telemetry(self) -> None:
        for handle, unsubscribe in self._direct:
            unsubscribe(handle)
        self._direct = []
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks.clear()

    async def _pump(self, subscribe: Callable[[], AsyncIterator[Any]], handler: Callable[[Any], None]) -> None:
        gen = subscribe()
        try:
            async for value in gen:
                handler(value)
        finally:
            await gen.aclose()

    def _sample(self, name: str, *values: Any) -> float:
        now = self._clock()
        self._feed.sample(name, self.sysid, *values, t=now)
        return now

    def _heard(self, now: float) -> None:
        self.state.last_heard = now

    def _on_ned(self, pv: Any) -> None:
        p, v = pv.position, pv.velocity
        ned = (p.north_m, p.east_m, p.down_m)
        vel = (v.north_m_s, v.east_m_s, v.down_m_s)
        now = self._sample("ned", *ned, *vel)
        s = self.state
        s.ned, s.vel = ned, vel
        if s.setpoint is not None:
            s.error_m = math.dist(ned, s.setpoint)
        self._heard(now)

    def _on_position(self, pos: Any) -> None:
        values = (pos.latitude_deg, pos.longitude_deg, pos.absolute_altitude_m, pos.relative_altitude_m)
        self.state.global_pos = values
        self._heard(self._sample("gps", *values))

    def _on_global_position(self, message: MavlinkMessage) -> None:
        """The sender's own clock and position, which MAVSDK's position leaves out: two autopilots with this
        sysid give themselves away by them (`identity.py`). GLOBAL_POSITION_INT comes at the position rate."""
        if message.component_id == AUTOPILOT_COMPONENT_ID:
            f = json.loads(message.fields_json)
            self.state.identity.sample(f["time_boot_ms"], f["lat"] / 1e7, f["lon"] / 1e7)

    def _on_home(self, home: Any) -> None:
        self.state.home = (home.latitude_deg, home.longitude_deg, home.absolute_altitude_m)
        self._heard(self._clock())

    def _on_battery(self, bat: Any) -> None:
        pct = bat.remaining_percent
        self.state.battery_pct = None if math.isnan(pct) else pct
        self.state.voltage_v = None if math.isnan(bat.voltage_v) else bat.voltage_v
        self._heard(self._sample("battery", self.state.battery_pct, self.state.voltage_v))

    def _on_mode(self, mode: Any) -> None:
        self.state.mode = mode.name
        self._heard(self._sample("mode", mode.name))

    def _on_armed(self, armed: bool) -> None:
        self.state.armed = bool(armed)
        self._heard(self._sample("armed", bool(armed)))

    def _on_landed(self, landed: Any) -> None:
        self.state.landed = landed.name
        self._heard(self._sample("landed", landed.name))

    def _on_health(self, h: Any) -> None:
        s = self.state
        s.local_ok, s.global_ok = h.is_local_position_ok, h.is_global_position_ok
        s.home_ok, s.armable = h.is_home_position_ok, h.is_armable
        self._heard(self._sample("health", s.local_ok, s.global_ok, s.home_ok, s.armable))

    def _on_status_text(self, st: Any) -> None:
        self._feed.event("statustext", sysid=self.sysid, severity=st.type.name, text=st.text)
        self.state.status_texts.append(st.text)

    def _on_link(self, connected: bool) -> None:
        # Not a sign of life: MAVSDK reports the loss itself, 3 s after the last heartbeat.
        self.state.connected = bool(connected)
        self._sample("link", bool(connected))

    # --- setpoints (hot path, called by the one streaming task) ------------------------
    def send_setpoint(self, ned: Sequence[float], vel: Sequence[float], acc: Sequence[float], yaw_deg: float,
                      meant: Sequence[float] | None = None) -> None:
        """Position setpoint with velocity and acceleration feed-forward, local NED of this vehicle; `meant`
        (default `ned`) is where it is meant to be, which its tracking error is measured from (a setpoint
        sent ahead of the reference is not).

        Without the acceleration PX4 lags a moving setpoint by metres (see README, fidelity)."""
        self._offboard_now.set_position_velocity_acceleration_ned(
            PositionNedYaw(ned[0], ned[1], ned[2], yaw_deg),
            VelocityNedYaw(vel[0], vel[1], vel[2], yaw_deg),
            AccelerationNed(acc[0], acc[1], acc[2]))
        self.state.setpoint = ned if meant is None else meant

    # --- commands ---------------------------------------------------------------------
    async def _command(self, name: str, call: Callable[[], Any], timeout_s: float | None = None) -> None:
        """Send one command; an unanswered one goes again, up to RESEND_UNANSWERED times, if the vehicle was
        heard from meanwhile: a lossy link lost the command, while a vehicle silent all along has no link to
        send on (its loss is the watchdog's to report, and nothing more is sent to it)."""
        for attempt in range(RESEND_UNANSWERED + 1):
            sent = self._clock()
            try:
                await self._command_once(name, call, timeout_s)
                return
            except CommandFailed as err:
                if attempt == RESEND_UNANSWERED or not err.unanswered or self.state.last_heard < sent:
                    raise

    async def _command_once(self, name: str, call: Callable[[], Any], timeout_s: float | None) -> None:
        timeout = timeout_s or self._command_timeout_s
        self._feed.event("command", sysid=self.sysid, command=name)
        try:
            await asyncio.wait_for(call(), timeout)
        except (ActionError, OffboardError, MavlinkDirectError, ParamError) as err:
            result = err.result.name
            raise CommandFailed(self.sysid, name, result, unanswered=result in UNANSWERED_RESULTS) from None
        except asyncio.TimeoutError:
            raise CommandFailed(self.sysid, name, f"no answer in {timeout:.0f} s", unanswered=True) from None

    async def arm(self) -> None:
        await self._command("arm", self.action.arm)

    async def disarm(self) -> None:
        await self._command("disarm", self.action.disarm)

    async def set_takeoff_altitude(self, metres: float) -> None:
        await self._command("set_takeoff_altitude", lambda: self.action.set_takeoff_altitude(metres))

    async def get_param_int(self, name: str) -> int:
        """An INT32 parameter's value (PARAM_REQUEST_READ)."""
        got: list[int] = []

        async def read() -> None:
            got[:] = [await self.param.get_param_int(name)]

        await self._command(f"get {name}", read)
        return got[0]

    async def set_param_int(self, name: str, value: int) -> None:
        """Set an INT32 parameter (PARAM_SET, answered by its PARAM_VALUE)."""
        await self._command(f"set {name}={value}", lambda: self.param.set_param_int(name, value))

    async def takeoff(self) -> None:
        await self._command("takeoff", self.action.takeoff)

    async def start_offboard(self) -> None:
        await self._command("offboard_start", self.offboard.start)

    async def hold(self) -> None:
        await self._command("hold", self.action.hold)

    async def land(self) -> None:
        await self._command("land", self.action.land)

    async def return_to_launch(self) -> None:
        await self._command("return", self.action.return_to_launch)

    async def command_long(self, name: str, fields: dict[str, Any]) -> None:
        """Send a COMMAND_LONG that MAVSDK's plugins do not offer (`fields` as MAVLink names them; None is
        NaN), through its mavlink_direct plugin; anything but ACCEPTED fails."""
        message = MavlinkMessage("COMMAND_LONG", 0, 0, self.sysid, AUTOPILOT_COMPONENT_ID,
                                 json.dumps({"target_system": self.sysid, "target_component": AUTOPILOT_COMPONENT_ID,
                                             "confirmation": 0, **fields}))

        async def send() -> None:
            ack = json.loads((await self.direct.send_command(message)).fields_json)
            if ack.get("result") != 0:  # MAV_RESULT_ACCEPTED
                raise CommandFailed(self.sysid, name, f"MAV_RESULT {ack.get('result')}")

        await self._command(name, send)
