"""The fleet manager: one MAVSDK instance flies every vehicle of a fleet file through one plan.

Sequence: connect (every listed sysid, or an error naming the missing ones) ->
preflight (health, home, battery, position: a report per vehicle) -> arm ->
take off -> stream setpoints -> offboard -> follow the plan down to a low hover
over each home -> land each one once settled there (`landing.py`) -> disarm.

One asyncio task streams the setpoints of every vehicle at a steady rate (20 Hz
by default, ten times PX4's 2 Hz minimum; `stream.py`); a watchdog task turns a lost link, a vehicle off its trajectory or
out of offboard, two vehicles too close (`separation.py`), and Ctrl-C into a
`FaultEvent`; the flow checks for faults between steps (so no command is left
half-done) and hands them to the fleet policy (`policy.py`), whose decision is
carried out to the end and recorded.

Only systems listed in the fleet file get plugins, so nothing is ever sent to
any other system seen on a link; those are recorded as ignored.
"""

from __future__ import annotations

import asyncio
import math
import signal
from collections.abc import Awaitable, Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from mavsdk import LogLevel, log_subscribe
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkConnectionError

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet_file import FleetConfig
from clipswarm_gcs.fleet.landing import Touchdowns, land_when_settled
from clipswarm_gcs.fleet.policy import Action, Fault, FaultEvent, Policy, Response, respond
from clipswarm_gcs.fleet.separation import SeparationMonitor
from clipswarm_gcs.fleet.vehicle import CommandFailed, Vehicle
from clipswarm_gcs.mission.record import MissionWriter
from clipswarm_gcs.fleet.stream import FlightPath, SetpointStream
from clipswarm_gcs.frames import geodetic_to_enu, ned_to_enu


@dataclass
class FlightOptions:
    """How the manager flies; every number here is a command-line option of `fly`."""

    rate_hz: float = 20.0
    policy: Policy = Policy.DEFAULT
    connect_timeout_s: float = 15.0
    preflight_timeout_s: float = 15.0
    min_battery_pct: float = 30.0
    home_tolerance_m: float = 2.0  # a vehicle may boot this far from its home in the fleet file
    link_timeout_s: float = 1.5
    max_deviation_m: float = 3.0  # off its setpoint by more than this (for off_track_grace_s): a fault
    off_track_grace_s: float = 0.5
    pre_stream_s: float = 1.0  # setpoints stream this long before offboard is started
    takeoff_tolerance_m: float = 0.5
    takeoff_timeout_s: float = 40.0
    land_timeout_s: float = 90.0
    policy_hold_s: float = 3.0  # the others hold at least this long before they land
    arm_tries: int = 3
    telemetry_hz: float | None = None  # local position rate; None: 30 Hz up to 20 vehicles, 10 Hz above

    def rates(self, vehicles: int) -> tuple[float, float, float, float]:
        """(local position, global position, attitude, landed state) rates to ask each vehicle for."""
        small = vehicles <= 20
        return (self.telemetry_hz or (30.0 if small else 10.0), 5.0 if small else 2.0, 5.0 if small else 1.0,
                5.0 if small else 2.0)


@dataclass
class PreflightCheck:
    sysid: int
    name: str
    problems: list[str] = field(default_factory=list)
    battery_pct: float | None = None
    home_offset_m: float | None = None

    @property
    def ok(self) -> bool:
        return not self.problems


@dataclass
class StartState:
    """Where the vehicles really are, in the show frame, read after connecting."""

    sysids: list[int]
    origins: np.ndarray  # (N, 3) each vehicle's NED origin (where it booted), show frame
    positions: np.ndarray  # (N, 3) where each one stands now, show frame


@dataclass
class FlightReport:
    outcome: str  # "completed" | "aborted" | "interrupted"
    faults: list[str]
    decisions: list[str]
    landed: list[int]
    unaccounted: list[int]  # airborne or unknown at the end (link lost): named in the report
    streamed: dict[str, float]


class FlightInterrupted(Exception):
    """Ctrl-C before anything was armed: the run stops, nothing needs the policy."""


class _FaultStop(Exception):
    """Internal: a fault stopped the normal flow; the policy takes over."""

    def __init__(self, event: FaultEvent) -> None:
        super().__init__(event.describe())
        self.event = event


def check_flyable(config: FleetConfig, source: str = "fleet file") -> None:
    """What flying needs beyond a valid file: one MAVSDK instance tells systems apart by sysid
    only, and a port can be opened by one URL only (vehicles sharing a port share its URL)."""
    from clipswarm_gcs.fleet.sitl import url_port

    by_sysid: dict[int, str] = {}
    by_port: dict[int, str] = {}
    for v in config.vehicles:
        if v.sysid in by_sysid:
            raise UserError(f"{source}: {by_sysid[v.sysid]} and {v.name} both have sysid {v.sysid}; MAVSDK "
                            "could not tell them apart: give each vehicle its own sysid")
        by_sysid[v.sysid] = v.name
        port = url_port(v.url)
        first = next((u for p, u in by_port.items() if p == port), None)
        if first is not None and first != v.url:
            raise UserError(f"{source}: port {port} appears in two different URLs ({first} and {v.url}, "
                            f"{v.name}); vehicles sharing a port must share its URL exactly")
        by_port.setdefault(port, v.url)


MODE_GRACE_S = 3.0
"""Modes come with 1 Hz heartbeats: a vehicle is out of offboard only after three agree."""


class FleetManager:
    """Connects to and flies the vehicles of one fleet file; use as `async with`."""

    def __init__(self, config: FleetConfig, record: MissionWriter, options: FlightOptions | None = None,
                 *, on_message: Callable[[str, str], None] | None = None) -> None:
        self.config = config
        self.record = record
        self.options = options or FlightOptions()
        self.clock = record.now
        self.vehicles: dict[int, Vehicle] = {}
        self._names = {v.sysid: v.name for v in config.vehicles}
        self._urls = {v.sysid: v.url for v in config.vehicles}
        self._mavsdk: Mavsdk | None = None
        self._executor: ThreadPoolExecutor | None = None
        self._faults: asyncio.Queue[FaultEvent] = asyncio.Queue()
        self._fault_log: list[str] = []
        self._decisions: list[str] = []
        self._lost: set[int] = set()
        self._ignored: set[int] = set()
        self._stream: SetpointStream | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._flying: list[Vehicle] = []
        self._path: FlightPath | None = None
        self._following_since: float | None = None
        self._off_since: dict[int, float] = {}
        self._policy_running = False
        self._waiting_to_land: set[int] = set()
        self._blocked_by: dict[int, list[int]] = {}
        self._landing_sent: set[int] = set()
        self._touchdowns = Touchdowns(record)
        self._separation: SeparationMonitor | None = None
        self._log_seen: dict[str, tuple[float, int]] = {}
        self.phase = "connecting"  # what the screen shows; phases of the flight are also recorded
        self.progress = 0.0
        self.on_message = on_message or (lambda text, style="": None)

    # --- lifecycle ---------------------------------------------------------------------
    async def __aenter__(self) -> "FleetManager":
        log_subscribe(self._on_mavsdk_log)
        loop = asyncio.get_running_loop()
        # The asyncio API runs each waiting call on the loop's default executor: give it
        # a thread per vehicle so that a fleet-wide arm or land runs in parallel.
        self._executor = ThreadPoolExecutor(max_workers=2 * len(self.config.vehicles) + 8,
                                            thread_name_prefix="mavsdk")
        loop.set_default_executor(self._executor)
        self._mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, self._on_signal, sig)
            except (NotImplementedError, RuntimeError):  # not the main thread (tests)
                pass
        return self

    async def __aexit__(self, *exc: Any) -> None:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.remove_signal_handler(sig)
            except (NotImplementedError, RuntimeError):
                pass
        await self._stop_tasks()
        for v in self.vehicles.values():
            await v.stop_telemetry()
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)

    def _on_mavsdk_log(self, level: LogLevel, message: str, file: str | None, line: int) -> bool:
        """MAVSDK's warnings go to the record, each distinct line at most every 5 s (with a count)."""
        if level >= LogLevel.WARN:
            now = self.clock()
            last, skipped = self._log_seen.get(message, (-math.inf, 0))
            if now - last >= 5.0:
                self.record.event("mavsdk_log", level=level.name, message=message, repeated=skipped)
                self._log_seen[message] = (now, 0)
            else:
                self._log_seen[message] = (last, skipped + 1)
        return True  # never print: the screen belongs to the live table

    def _on_signal(self, sig: int) -> None:
        if self._policy_running:
            self.on_message("the fleet policy is running; it will finish and land the fleet", "bold yellow")
            return
        self._fault(FaultEvent(Fault.INTERRUPT, None, signal.Signals(sig).name))

    # --- connect ---------------------------------------------------------------------------
    async def connect(self) -> list[Vehicle]:
        """Open each distinct URL once and wait for every listed sysid; name the missing ones."""
        assert self._mavsdk is not None
        urls = list(dict.fromkeys(v.url for v in self.config.vehicles))
        for url in urls:
            try:
                await self._mavsdk.add_any_connection(url)
            except MavsdkConnectionError as err:
                raise UserError(f"cannot open connection {url}: {err}; is the port free and the URL right?") from None
        self.record.event("connections", urls=urls)
        wanted = set(self._names)
        rates = self.options.rates(len(wanted))
        self.record.event("telemetry_rates", ned_hz=rates[0], gps_hz=rates[1], attitude_hz=rates[2],
                          landed_hz=rates[3])
        starting: list[asyncio.Task[None]] = []
        deadline = self.clock() + self.options.connect_timeout_s
        while True:
            for system in await self._mavsdk.get_systems():
                sid = await system.get_system_id()
                if sid in self.vehicles or sid in self._ignored or not await system.has_autopilot():
                    continue
                if sid not in wanted:
                    self._ignored.add(sid)
                    self.record.event("ignored_system", sysid=sid, reason="not in the fleet file")
                    continue
                v = Vehicle(sid, self._names[sid], self._urls[sid], system, record=self.record, clock=self.clock)
                v.state.status = "connected"
                self.vehicles[sid] = v
                self.record.event("connected", sysid=sid, url=self._urls[sid])
                # Telemetry rates first, subscriptions after: PX4 starts at ~140 messages a second.
                starting.append(asyncio.create_task(self._start_vehicle(v, rates)))
            missing = sorted(wanted - set(self.vehicles))
            if not missing:
                break
            try:
                self._interrupted_on_ground()
            except FlightInterrupted:
                await asyncio.gather(*starting, return_exceptions=True)
                raise
            if self.clock() > deadline:
                await asyncio.gather(*starting, return_exceptions=True)
                names = ", ".join(f"{self._names[s]} (sysid {s} on {self._urls[s]})" for s in missing)
                self.record.event("connect_failed", missing=missing)
                raise UserError(f"{len(missing)} of {len(wanted)} vehicles not heard from within "
                                f"{self.options.connect_timeout_s:g} s: {names}; check that they run and "
                                "that url and sysid in the fleet file match them")
            await asyncio.sleep(0.1)
        await asyncio.gather(*starting)
        return [self.vehicles[s] for s in self.config.sysids]

    async def _start_vehicle(self, v: Vehicle, rates: tuple[float, float, float, float]) -> None:
        await v.set_rates(*rates)
        v.start_telemetry()

    # --- preflight -------------------------------------------------------------------------
    async def preflight(self) -> list[PreflightCheck]:
        """Wait (up to the preflight timeout) for every vehicle to be ready; report each one."""
        self.phase = "preflight"
        deadline = self.clock() + self.options.preflight_timeout_s
        while True:
            checks = [self._check(v) for v in self._ordered()]
            if all(c.ok for c in checks) or self.clock() > deadline:
                break
            self._interrupted_on_ground()
            await asyncio.sleep(0.2)
        for c in checks:
            self.record.event("preflight", sysid=c.sysid, ok=c.ok, problems=c.problems,
                              battery_pct=c.battery_pct, home_offset_m=c.home_offset_m)
            self.vehicles[c.sysid].state.status = "ready" if c.ok else "failed"
        await asyncio.gather(*(v.stop_health() for v in self.vehicles.values()))
        return checks

    def _interrupted_on_ground(self) -> None:
        """Before arming, Ctrl-C just stops (faults of vehicles on the ground wait for `fly`)."""
        pending = list(self._faults._queue)  # type: ignore[attr-defined]
        if any(e.fault is Fault.INTERRUPT for e in pending):
            raise FlightInterrupted("interrupted before anything was armed")

    async def refuse_preflight(self, checks: list[PreflightCheck]) -> None:
        """A failed preflight is a fault too: the policy decides (on the ground: disarm, nothing flies)."""
        bad = [c for c in checks if not c.ok]
        event = FaultEvent(Fault.PREFLIGHT, bad[0].sysid if len(bad) == 1 else None,
                           "; ".join(f"{c.name}: {', '.join(c.problems)}" for c in bad))
        self._fault(event)
        self._faults.get_nowait()
        await self._carry_out(event)

    def _check(self, v: Vehicle) -> PreflightCheck:
        s = v.state
        c = PreflightCheck(v.sysid, s.name, battery_pct=s.battery_pct)
        if s.link_age(self.clock()) > self.options.link_timeout_s:
            c.problems.append("no telemetry")
        if not s.local_ok:
            c.problems.append("local position not ok")
        if not s.global_ok:
            c.problems.append("global position not ok")
        if not s.home_ok or s.home is None:
            c.problems.append("no home position")
        if not s.armable:
            c.problems.append("not armable (pre-arm checks fail)")
        if s.battery_pct is None:
            c.problems.append("no battery report")
        elif s.battery_pct < self.options.min_battery_pct:
            c.problems.append(f"battery {s.battery_pct:.0f}% below {self.options.min_battery_pct:.0f}%")
        if s.ned is None or s.global_pos is None:
            c.problems.append("no position yet")
        if s.armed:
            c.problems.append("already armed")
        if s.airborne:
            c.problems.append("in the air")
        if s.ned is not None and s.global_pos is not None and self.config.show.origin is not None:
            start = self._start_of(v)
            home = self.config.homes()[self.config.sysids.index(v.sysid)]
            c.home_offset_m = float(np.linalg.norm(start[1][:2] - home[:2]))
            if c.home_offset_m > self.options.home_tolerance_m:
                c.problems.append(f"stands {c.home_offset_m:.1f} m from its home in the fleet file")
        return c

    def _start_of(self, v: Vehicle) -> tuple[np.ndarray, np.ndarray]:
        """(NED origin, position) of a vehicle in the show frame, from its GPS and local position."""
        s = v.state
        assert s.ned is not None
        o = self.config.show.origin
        if o is not None and s.global_pos is not None:
            lat, lon, amsl, _ = s.global_pos
            here = geodetic_to_enu(lat, lon, amsl, (o.lat, o.lon, o.alt))
            origin = here - ned_to_enu(np.asarray(s.ned), np.zeros(3))
        else:  # no geodetic anchor: trust the fleet file's homes as the NED origins
            origin = self.config.homes()[self.config.sysids.index(v.sysid)]
            here = ned_to_enu(np.asarray(s.ned), origin)
        return origin, here

    def start_state(self) -> StartState:
        """The vehicles' real origins and positions (show frame): the planner's input."""
        vs = self._ordered()
        pairs = [self._start_of(v) for v in vs]
        return StartState(sysids=[v.sysid for v in vs], origins=np.array([p[0] for p in pairs]),
                          positions=np.array([p[1] for p in pairs]))

    def _ordered(self) -> list[Vehicle]:
        return [self.vehicles[s] for s in self.config.sysids if s in self.vehicles]

    # --- flying ------------------------------------------------------------------------------
    async def fly(self, path: FlightPath) -> FlightReport:
        """Arm, take off, follow `path`, land, disarm; on a fault, carry out the fleet policy."""
        missing = [s for s in path.sysids if s not in self.vehicles]
        if missing:
            raise UserError(f"the plan flies vehicles {missing} that are not connected; re-plan for this fleet")
        self._flying = [self.vehicles[s] for s in path.sysids]  # the others stay on the ground, unarmed
        self._stream = SetpointStream(self._flying, path, self.record, self.clock, self.options.rate_hz,
                                      drag=self.config.airframe.drag)
        self._path = path
        self._separation = SeparationMonitor(path.origins, self.config.limits.min_separation)
        self._tasks = [asyncio.create_task(self._watchdog(), name="watchdog")]
        outcome = "completed"
        try:
            await self._arm_all()
            await self._takeoff_all(dict(zip(path.sysids, map(float, path.takeoff_altitudes))))
            self._tasks.append(asyncio.create_task(self._stream.run(), name="setpoints"))
            self._stream.follow(path.sysids)
            await self._start_offboard()
            await self._follow(path)
            await self._land(list(path.sysids))
        except _FaultStop as f:
            outcome = "interrupted" if f.event.fault is Fault.INTERRUPT else "aborted"
            await self._carry_out(f.event)
        finally:
            await self._stop_tasks()
            self._touchdowns.update([v.state for v in self._flying])
        return self._report(outcome)

    async def _stop_tasks(self) -> None:
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks = []

    def _raise_pending(self) -> None:
        if not self._faults.empty():
            raise _FaultStop(self._faults.get_nowait())

    async def _wait(self, done: Callable[[], bool], timeout_s: float, on_timeout: Callable[[], FaultEvent],
                    step: float = 0.05) -> None:
        deadline = self.clock() + timeout_s
        while not done():
            self._raise_pending()
            if self.clock() > deadline:
                self._fault(on_timeout())
                self._raise_pending()
            await asyncio.sleep(step)
        self._raise_pending()

    async def _all(self, calls: dict[int, Callable[[], Awaitable[None]]], fault: Fault) -> None:
        """Run one command on many vehicles at once; the first refusal becomes `fault` (after all return)."""
        results = await asyncio.gather(*(call() for call in calls.values()), return_exceptions=True)
        for sid, err in zip(calls, results):
            if isinstance(err, BaseException) and not isinstance(err, CommandFailed):
                raise err
        for sid, err in zip(calls, results):
            if isinstance(err, CommandFailed):
                self.vehicles[sid].state.status = "refused"
                self.vehicles[sid].state.faults.append(str(err))
                self._fault(FaultEvent(fault, sid, str(err)))
        self._raise_pending()

    def _set_phase(self, name: str, progress: float | None = None) -> None:
        if name != self.phase:
            self.record.event("phase", phase=name)
        self.phase = name
        if progress is not None:
            self.progress = progress

    async def _arm_all(self) -> None:
        self._set_phase("arming", 0.0)
        self._raise_pending()

        async def arm(v: Vehicle) -> None:
            for attempt in range(self.options.arm_tries):
                try:
                    await v.arm()
                    v.state.status = "armed"
                    return
                except CommandFailed:
                    if attempt == self.options.arm_tries - 1:
                        raise
                    await asyncio.sleep(0.5)

        await self._all({v.sysid: (lambda v=v: arm(v)) for v in self._flying}, Fault.ARM_REFUSED)

    async def _takeoff_all(self, altitudes: dict[int, float]) -> None:
        """PX4 takeoff, each vehicle straight up to the height of its first hover point in the plan."""
        self._set_phase("takeoff")
        vs = self._flying
        await self._all({v.sysid: (lambda v=v: v.set_takeoff_altitude(altitudes[v.sysid])) for v in vs},
                        Fault.TAKEOFF_FAILED)
        await self._all({v.sysid: v.takeoff for v in vs}, Fault.TAKEOFF_FAILED)
        for v in vs:
            v.state.status = "takeoff"
        tol = self.options.takeoff_tolerance_m

        def up(v: Vehicle) -> bool:
            return v.state.ned is not None and -v.state.ned[2] >= altitudes[v.sysid] - tol

        def slowest() -> FaultEvent:
            low = [v for v in vs if not up(v)]
            return FaultEvent(Fault.TAKEOFF_FAILED, low[0].sysid,
                              f"{len(low)} vehicle(s) not at take-off height after "
                              f"{self.options.takeoff_timeout_s:g} s")

        await self._wait(lambda: all(up(v) for v in vs), self.options.takeoff_timeout_s, slowest)

    async def _start_offboard(self) -> None:
        self._set_phase("offboard")
        await asyncio.sleep(self.options.pre_stream_s)  # PX4 wants setpoints before the switch
        self._raise_pending()
        await self._all({v.sysid: v.start_offboard for v in self._flying}, Fault.OFFBOARD_REFUSED)
        for v in self._flying:
            v.state.status = "offboard"

    async def _follow(self, path: FlightPath) -> None:
        assert self._stream is not None
        now = self.clock()
        self._stream.plan_clock.run(now, path.start, 1.0, stop_at=path.end)
        self._following_since = now
        span = max(path.end - path.start, 1e-9)
        while not self._stream.plan_clock.reached(self.clock()):
            self._raise_pending()
            t = self._stream.plan_clock(self.clock())[0]
            self._set_phase(path.phase_at(t), (t - path.start) / span)
            for v in self._flying:
                v.state.status = self.phase
            await asyncio.sleep(0.05)
        self._following_since = None
        self._set_phase("settling", 1.0)

    async def _land(self, sysids: list[int]) -> None:
        """Land each of these vehicles once it has settled on the plan's last hover, low over its
        home; then disarm them."""

        async def land(ready: list[int]) -> None:
            for sid in ready:
                self._release(sid)
            await self._all({sid: self.vehicles[sid].land for sid in ready}, Fault.COMMAND_FAILED)
            for sid in ready:
                self.vehicles[sid].state.status = "landing"

        await land_when_settled([self.vehicles[s] for s in sysids], self.clock, self.record, land,
                                self._raise_pending)
        self._set_phase("landing")
        await self._wait(lambda: all(self._on_ground(s) for s in sysids), self.options.land_timeout_s,
                         lambda: FaultEvent(Fault.COMMAND_FAILED, next(s for s in sysids if not self._on_ground(s)),
                                            "not landed in time"))
        await self._disarm_landed(sysids)

    def _on_ground(self, sid: int) -> bool:
        s = self.vehicles[sid].state
        return s.on_ground

    async def _disarm_landed(self, sysids: list[int]) -> None:
        """PX4 disarms by itself a moment after touching down; disarm any that did not."""
        deadline = self.clock() + 4.0
        while any(self.vehicles[s].state.armed for s in sysids) and self.clock() < deadline:
            await asyncio.sleep(0.1)
        for sid in sysids:
            v = self.vehicles[sid]
            if v.state.armed and sid not in self._lost:
                try:
                    await v.disarm()
                except CommandFailed as err:
                    self.record.event("command_failed", sysid=sid, error=str(err))
            if not v.state.armed:
                v.state.status = "landed"

    # --- watchdog ----------------------------------------------------------------------------
    async def _watchdog(self) -> None:
        """10 Hz: lost links, vehicles off their setpoint or kicked out of offboard, pairs too close."""
        o = self.options
        while True:
            now = self.clock()
            self._touchdowns.update([v.state for v in self._flying])
            for v in self._ordered():
                s, sid = v.state, v.sysid
                # Telemetry age, not MAVSDK's heartbeat-based state: heartbeats come at 1 Hz, so on
                # a lossy link three in a row go missing far more often than 1.5 s of 30 Hz telemetry.
                lost = s.link_age(now) > o.link_timeout_s
                if lost and sid not in self._lost:
                    self._lost.add(sid)
                    s.status = "lost"
                    self.record.event("link_lost", sysid=sid, last_heard=round(s.last_heard, 3),
                                      last_ned=s.ned)
                    if v in self._flying:  # a grounded, unarmed vehicle out of reach endangers nobody
                        self._fault(FaultEvent(Fault.LINK_LOST, sid, f"silent for {s.link_age(now):.1f} s"))
                elif not lost and sid in self._lost:
                    self._lost.discard(sid)
                    self.record.event("link_back", sysid=sid)
                if self._following_since is None or lost or self._stream is None \
                        or sid not in self._stream.following():
                    self._off_since.pop(sid, None)
                    continue
                bad = None
                if s.error_m is not None and s.error_m > o.max_deviation_m:
                    bad = (Fault.OFF_TRACK, f"{s.error_m:.1f} m from its setpoint (limit {o.max_deviation_m:g} m)")
                elif s.mode != "OFFBOARD" and now - self._following_since > 1.0:
                    bad = (Fault.COMMAND_FAILED, f"left offboard (mode {s.mode})")
                grace = o.off_track_grace_s if bad is None or bad[0] is Fault.OFF_TRACK else MODE_GRACE_S
                if bad is None:
                    self._off_since.pop(sid, None)
                elif now - self._off_since.setdefault(sid, now) >= grace:
                    self._off_since.pop(sid, None)
                    s.status = "faulty"
                    self._fault(FaultEvent(bad[0], sid, bad[1]))
            self._watch_separation()
            await asyncio.sleep(0.1)

    def _watch_separation(self) -> None:
        """Every pair of vehicles heard from, one of them in the air: nearer than min_separation is a fault."""
        assert self._separation is not None
        known = [v for v in self._ordered() if v.state.ned is not None and v.sysid not in self._lost]
        ned = np.array([v.state.ned for v in known], float).reshape(-1, 3)
        conflicts = self._separation.check([v.sysid for v in known], ned,
                                           np.array([v.state.airborne for v in known], bool))
        for c in conflicts:
            for sid in (c.lower, c.upper):
                self.vehicles[sid].state.status = "faulty"
            self._fault(FaultEvent(Fault.TOO_CLOSE, c.lower, f"{c.distance_m:.2f} m apart, below min_separation "
                                   f"{self._separation.min_separation:g} m", peer=c.upper))

    def _fault(self, event: FaultEvent) -> None:
        """Record a fault; unless the policy already runs, the flow acts on it at its next step."""
        self.record.event("fault", sysid=event.sysid, fault=event.fault.value, detail=event.detail, peer=event.peer)
        self._fault_log.append(event.describe())
        self.on_message(f"fault: {event.describe()}", "bold red")
        if not self._policy_running:
            self._faults.put_nowait(event)

    # --- the policy, carried out -------------------------------------------------------------
    def _reachable(self) -> set[int]:
        return {sid for sid in self.vehicles if sid not in self._lost}

    def _airborne(self) -> set[int]:
        return {sid for sid, v in self.vehicles.items()
                if v.state.airborne}

    async def _carry_out(self, event: FaultEvent) -> None:
        """Decide with the policy, then do it to the end: nobody is left in the air if it can be helped.

        How each action is flown: a healthy vehicle on the plan holds by freezing its setpoint,
        and lands (or returns) by flying the plan's path home with the others, then landing
        over its home; the faulty vehicle, and any vehicle not on the plan, gets PX4's Hold,
        Land or Return mode. A PX4 landing waits (in Hold) while another airborne vehicle is
        below it within the minimum separation, e.g. in a vertical formation.
        """
        self._policy_running = True
        while not self._faults.empty():  # faults raised meanwhile are in the record and log already
            self._faults.get_nowait()
        self._following_since = None
        t_fault = self._stream.plan_clock.freeze(self.clock()) if self._stream is not None else None
        faulty = event.vehicles
        response = respond(self.options.policy, event, vehicles=set(self.vehicles), airborne=self._airborne(),
                           armed={s for s, v in self.vehicles.items() if v.state.armed},
                           reachable=self._reachable())
        self._decide(response)
        self._set_phase("policy")
        await self._apply(response.now, faulty, t_fault)
        if response.then:
            first = {s for s, a in response.now.items() if a in (Action.LAND, Action.RETURN)}
            t_end = self.clock() + self.options.policy_hold_s
            deadline = self.clock() + self.options.land_timeout_s
            while self.clock() < deadline:
                settled = all(self._on_ground(s) or s in self._lost or s in self._waiting_to_land for s in first)
                if settled and self.clock() >= t_end:
                    break
                await asyncio.sleep(0.1)
            await self._apply(response.then, faulty, t_fault)
        await self._settle()
        self._policy_running = False

    def _decide(self, response: Response) -> None:
        text = f"{self.options.policy.value} policy on {response.reason}: {response.summary()}"
        self._decisions.append(text)
        self.record.event("policy", policy=self.options.policy.value, reason=response.reason,
                          now={s: a.value for s, a in response.now.items()},
                          then={s: a.value for s, a in response.then.items()})
        self.on_message(text, "bold yellow")

    async def _apply(self, actions: dict[int, Action], faulty: set[int], t_fault: float | None) -> None:
        """Carry out per-vehicle actions (see `_carry_out` for how each one is flown)."""
        stream = self._stream

        def on_plan(sid: int) -> bool:
            return stream is not None and stream.streamed(sid) and sid not in faulty and sid not in self._lost

        homeward = [s for s, a in actions.items() if a in (Action.LAND, Action.RETURN) and on_plan(s)]
        calls: dict[int, Callable[[], Awaitable[None]]] = {}
        for sid, act in actions.items():
            v = self.vehicles[sid]
            if sid in self._lost:
                self._release(sid)  # nothing reaches it; its own failsafe flies it
                continue
            if act is Action.NONE or sid in homeward:
                continue
            if act is Action.HOLD:
                if on_plan(sid):
                    stream.hold(sid, v.state.setpoint or v.state.ned)
                else:
                    self._release(sid)
                    calls[sid] = v.hold
                v.state.status = "holding"
            elif act is Action.LAND:
                self._release(sid)
                self._waiting_to_land.add(sid)  # `_land_when_clear` sends Land once nobody is below it
                calls[sid] = v.hold
                v.state.status = "holding"
            elif act is Action.RETURN:
                self._release(sid)
                calls[sid] = v.return_to_launch
                v.state.status = "returning"
            elif act is Action.DISARM:
                calls[sid] = v.disarm
        await self._run_policy_calls(calls)
        await self._land_when_clear()
        if homeward:
            await self._fly_home(homeward, t_fault)
            await self._land_when_clear()

    def _release(self, sid: int) -> None:
        if self._stream is not None:
            self._stream.release(sid)

    async def _run_policy_calls(self, calls: dict[int, Callable[[], Awaitable[None]]]) -> None:
        results = await asyncio.gather(*(c() for c in calls.values()), return_exceptions=True)
        for sid, r in zip(calls, results):
            if isinstance(r, BaseException):
                self.record.event("command_failed", sysid=sid, error=str(r))
                self.on_message(f"vehicle {sid}: {r}", "red")

    def _show_position(self, sid: int) -> np.ndarray | None:
        ned = self.vehicles[sid].state.ned
        if ned is None or self._path is None:
            return None
        return ned_to_enu(np.asarray(ned), self._path.origins[sid])

    def _below(self, sid: int) -> list[int]:
        """Airborne vehicles under `sid` closer than the minimum separation sideways: its way down."""
        me = self._show_position(sid)
        if me is None:
            return []
        out = []
        for other in self._airborne() - {sid}:
            p = self._show_position(other)
            if p is not None and p[2] < me[2] and np.hypot(*(p[:2] - me[:2])) < self.config.limits.min_separation:
                out.append(other)
        return sorted(out)

    async def _land_when_clear(self) -> None:
        """Send PX4 Land to the vehicles waiting for it whose way down is free."""
        ready = []
        for sid in sorted(self._waiting_to_land):
            blockers = self._below(sid)
            if sid in self._lost:
                self._waiting_to_land.discard(sid)
            elif blockers:
                if self._blocked_by.get(sid) != blockers:
                    self._blocked_by[sid] = blockers
                    self.record.event("land_delayed", sysid=sid, below=blockers)
                    self.on_message(f"vehicle {sid} holds: {blockers} below it", "yellow")
            else:
                ready.append(sid)
        for sid in ready:
            self._waiting_to_land.discard(sid)
            self._landing_sent.add(sid)
            self.vehicles[sid].state.status = "landing"
        await self._run_policy_calls({sid: self.vehicles[sid].land for sid in ready})

    async def _fly_home(self, sysids: list[int], t_fault: float | None) -> None:
        """Take these vehicles along the plan to a hover over their homes, then land them.

        The plan is collision-free as a whole at every plan time, so running its clock back
        to the first hover (or on to the last) for all of them together stays collision-free
        among them; stretches where nobody moves are skipped. Of the two ways, the one that
        keeps farther from the vehicles that stay behind (held, faulty, lost) is taken, or the
        shorter one if both keep the checked separation from them (on to the end comes down to
        the low hover over home, from which PX4 lands close to it).
        """
        assert self._stream is not None
        path, stream = self._path, self._stream
        t = t_fault if t_fault is not None else stream.plan_clock.freeze(self.clock())
        staying = [s for s in self._airborne() if s not in sysids]
        options = [(path.still_until(t), path.start, -1.0), (t, path.end, 1.0)]
        scored = [(self._clearance(sysids, staying, a, b), a, b, r) for a, b, r in options]
        clear = self.config.limits.checked_separation
        clearance, t_from, target, rate = max(scored, key=lambda x: (min(x[0], clear), -abs(x[2] - x[1])))
        for sid in sysids:
            stream.follow([sid])
            self.vehicles[sid].state.status = "going home"
        stream.plan_clock.run(self.clock(), t_from, rate, stop_at=target)
        self.record.event("homeward", sysids=sysids, from_plan_t=round(t_from, 3), to_plan_t=target,
                          clearance_m=round(clearance, 3), staying=staying)
        if clearance < self.config.limits.min_separation:
            self.on_message(f"going home passes {clearance:.1f} m from vehicles {staying}", "bold red")
        deadline = self.clock() + abs(target - t_from) + 30.0
        while not stream.plan_clock.reached(self.clock()) and self.clock() < deadline:
            await asyncio.sleep(0.05)

        async def land(ready: list[int]) -> None:
            for sid in ready:
                self._release(sid)
                self._waiting_to_land.add(sid)
            await self._land_when_clear()

        await land_when_settled([self.vehicles[s] for s in sysids if s not in self._lost], self.clock, self.record,
                                land)

    def _clearance(self, moving: list[int], staying: list[int], t_from: float, t_to: float) -> float:
        """Closest approach of `moving` (flying the plan from t_from to t_to) to where `staying` are now."""
        fixed = [p for p in (self._show_position(s) for s in staying) if p is not None]
        if not fixed or t_from == t_to:
            return math.inf
        times = np.linspace(t_from, t_to, max(2, int(abs(t_to - t_from) * 10)))
        pos = self._path.positions_enu(times, moving)  # (S, n, 3)
        d = np.linalg.norm(pos[:, :, None, :] - np.asarray(fixed)[None, None], axis=-1)
        return float(d.min())

    async def _settle(self) -> None:
        """Land every reachable airborne vehicle (those whose link came back too), then disarm."""
        deadline = self.clock() + self.options.land_timeout_s
        while self.clock() < deadline:
            up = [s for s in self._airborne() if s not in self._lost]
            for sid in up:
                v = self.vehicles[sid]
                streamed = self._stream is not None and self._stream.streamed(sid)
                if not streamed and sid not in self._waiting_to_land and \
                        v.state.mode not in ("LAND", "RETURN_TO_LAUNCH") and sid not in self._landing_sent:
                    self._landing_sent.add(sid)  # e.g. its link came back: bring it down too
                    self.record.event("policy_land", sysid=sid, reason=f"airborne in mode {v.state.mode}")
                    self._waiting_to_land.add(sid)
            await self._land_when_clear()
            if not up:
                break
            await asyncio.sleep(0.2)
        await self._disarm_landed([s for s in self.vehicles if self._on_ground(s)])

    def _report(self, outcome: str) -> FlightReport:
        landed = sorted(s for s, v in self.vehicles.items() if self._on_ground(s) and not v.state.armed)
        unaccounted = sorted(set(self.vehicles) - set(landed))
        stream = self._stream
        streamed: dict[str, float] = {}
        if stream is not None and stream.durations:
            late, took = np.asarray(stream.lateness) * 1000, np.asarray(stream.durations) * 1000
            streamed = {"ticks": float(stream.ticks), "late_ticks": float(stream.late_ticks),
                        "rate_hz": self.options.rate_hz, "late_p99_ms": float(np.percentile(late, 99)),
                        "late_max_ms": float(late.max()), "tick_p99_ms": float(np.percentile(took, 99)),
                        "tick_max_ms": float(took.max())}
        return FlightReport(outcome=outcome, faults=list(self._fault_log), decisions=list(self._decisions),
                            landed=landed, unaccounted=unaccounted, streamed=streamed)
