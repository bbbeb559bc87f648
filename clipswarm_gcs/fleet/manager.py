"""The fleet manager: one MAVSDK instance flies every vehicle of a fleet file through one plan.

Sequence: connect (every listed sysid, or an error naming the missing ones) ->
preflight (`preflight.py`: a report per vehicle) -> arm -> take off -> stream
setpoints -> offboard -> follow the plan down to a low hover over each home ->
land each one once settled there (`landing.py`) -> disarm.

One asyncio task streams the setpoints of every vehicle at a steady rate (20 Hz
by default, ten times PX4's 2 Hz minimum; `stream.py`); a watchdog task (`watchdog.py`)
turns a lost link, a vehicle off its trajectory or out of offboard, and two vehicles
too close into faults, as the signal handler does Ctrl-C (`faults.py`). The flow checks
for faults between steps (so no command is left half-done) and hands them to the fleet
policy (`policy.py`), whose decision is carried out to the end (`responses.py`).
Everything that happens goes to one `FlightFeed` (`events.py`): the record, the screen.
A light task (`lights.py`) sends each flying vehicle the plan's light when it changes.

Only systems listed in the fleet file get plugins, so nothing is ever sent to
any other system seen on a link; those are recorded as ignored.
"""

from __future__ import annotations

import asyncio
import math
import signal
from collections.abc import Awaitable, Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from mavsdk import LogLevel, log_subscribe, log_unsubscribe
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkConnectionError

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet.events import FlightFeed, FlightSink
from clipswarm_gcs.fleet.failsafes import Failsafes
from clipswarm_gcs.fleet.faults import FaultInbox, FaultStop
from clipswarm_gcs.fleet.flight_state import FlightState
from clipswarm_gcs.fleet.landing import Touchdowns, disarm_landed, land_when_settled
from clipswarm_gcs.fleet.options import FlightOptions
from clipswarm_gcs.fleet.policy import Fault, FaultEvent, Policy, drops_out
from clipswarm_gcs.fleet.preflight import PreflightCheck, StartState, start_state, wait_until_ready
from clipswarm_gcs.fleet.reform import Reformer, ReformRequest
from clipswarm_gcs.fleet.responses import Responses
from clipswarm_gcs.fleet.separation import SeparationMonitor
from clipswarm_gcs.fleet.lights import Lights
from clipswarm_gcs.fleet.stream import FlightPath, SetpointStream
from clipswarm_gcs.fleet.supervisor import Supervisor
from clipswarm_gcs.fleet.vehicle import CommandFailed, Status, Vehicle, VehicleState
from clipswarm_gcs.fleet.watchdog import Watchdog
from clipswarm_gcs.fleet_file import FleetConfig, url_port
from clipswarm_gcs.frames import ned_to_enu

__all__ = ["FleetManager", "FlightInterrupted", "FlightOptions", "FlightReport", "check_flyable"]

TAKEOFF_RETRY_S = 5.0
"""A vehicle still on the ground this long after its take-off command gets it once more (and is armed again
first if PX4 has disarmed it): PX4 SITL now and then takes the command and does not climb. Half of PX4's
COM_DISARM_PRFLT (10 s), so that the vehicle is usually still armed."""
TAKEOFF_CLIMBED_M = 0.5
"""Height over home (m) above which a vehicle counts as climbing: it needs time, not a second command."""
PROGRESS_EVERY_S = 0.25
"""While the plan is followed, its progress goes to the feed at most this often (and on every change
of phase): the table redraws four times a second, a person reads no faster, and each call runs every
sink on the loop between two setpoint ticks."""


@dataclass
class FlightReport:
    outcome: str  # "completed" | "aborted" | "interrupted"
    faults: list[str]
    decisions: list[str]
    landed: list[int]
    unaccounted: list[int]  # airborne or unknown at the end (link lost): named in the report
    streamed: dict[str, float]
    dropped: dict[int, str] = field(default_factory=dict)  # out of a show that went on without them: why
    failed_sinks: list[str] = field(default_factory=list)  # feed sinks dropped after they raised


class FlightInterrupted(Exception):
    """Ctrl-C before anything was armed: the run stops, nothing needs the policy."""


def check_flyable(config: FleetConfig, source: str = "fleet file") -> None:
    """What flying needs beyond a valid file: one MAVSDK instance tells systems apart by sysid
    only, and a port can be opened by one URL only (vehicles sharing a port share its URL)."""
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


class FleetManager:
    """Connects to and flies the vehicles of one fleet file; use as `async with`."""

    def __init__(self, config: FleetConfig, feed: FlightFeed, options: FlightOptions | None = None) -> None:
        self.config = config
        self.feed = feed
        self.options = options or FlightOptions()
        self.clock = feed.now
        self.vehicles: dict[int, Vehicle] = {}
        self._names = {v.sysid: v.name for v in config.vehicles}
        self._urls = {v.sysid: v.url for v in config.vehicles}
        self._mavsdk: Mavsdk | None = None
        self._executor: ThreadPoolExecutor | None = None
        self._previous_executor: ThreadPoolExecutor | None = None
        self._faults = FaultInbox(feed)
        feed.on_critical = self._on_critical_sink
        self._failsafes = Failsafes(feed, lambda v: v.state.link_age(self.clock()) <= self.options.link_timeout_s)
        self._decisions: list[str] = []
        self._flight = FlightState()
        self._ignored: set[int] = set()
        self._stream: SetpointStream | None = None
        self._path: FlightPath | None = None
        self._responses: Responses | None = None
        self._watchdog: Watchdog | None = None
        self._tasks = Supervisor(feed, self._faults.report)
        self._flying: list[Vehicle] = []
        self._sent: dict[str, set[int]] = {"arm": set(), "takeoff": set(), "offboard": set(), "land": set()}
        """Who did each step of the show: after a drop-out the steps run again for the others only."""
        self._origins: dict[int, np.ndarray] = {}
        self._logging = False
        self._touchdowns = Touchdowns(feed)
        self._log_seen: dict[str, tuple[float, int]] = {}
        self._phase, self._progress, self._phase_told = "", 0.0, -math.inf

    def states(self) -> list[VehicleState]:
        """The latest state of every connected vehicle, by sysid (what the screen and a live view show)."""
        return [self.vehicles[s].state for s in sorted(self.vehicles)]

    # --- lifecycle ---------------------------------------------------------------------
    async def __aenter__(self) -> "FleetManager":
        try:
            self._enter()
        except BaseException:
            await self.__aexit__()
            raise
        return self

    def _enter(self) -> None:
        loop = asyncio.get_running_loop()
        # MAVSDK's asyncio API runs each waiting call with run_in_executor(None, ...), on the loop's
        # default executor: give it a thread per vehicle so that a fleet-wide arm or land runs in
        # parallel, and put the loop's own back afterwards (asyncio has no getter for it).
        self._executor = ThreadPoolExecutor(max_workers=2 * len(self.config.vehicles) + 8,
                                            thread_name_prefix="mavsdk")
        self._previous_executor = getattr(loop, "_default_executor", None)
        loop.set_default_executor(self._executor)
        self._mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, self._on_signal, sig)
            except (NotImplementedError, RuntimeError):  # not the main thread (tests)
                pass
        log_subscribe(self._on_mavsdk_log)  # last: nothing after it can fail and leave it subscribed
        self._logging = True

    async def __aexit__(self, *exc: Any) -> None:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.remove_signal_handler(sig)
            except (NotImplementedError, RuntimeError):
                pass
        await self._tasks.stop()
        await self._failsafes.restore(self.vehicles.values())
        for v in self.vehicles.values():
            await v.stop_telemetry()
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None
        if self._logging:
            log_unsubscribe()  # after destroy, whose warnings still go to the record
            self._logging = False
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None
            loop._default_executor = self._previous_executor  # type: ignore[attr-defined]
            self._previous_executor = None

    def _on_mavsdk_log(self, level: LogLevel, message: str, file: str | None, line: int) -> bool:
        """MAVSDK's warnings go to the feed, each distinct line at most every 5 s (with a count)."""
        if level >= LogLevel.WARN:
            now = self.clock()
            last, skipped = self._log_seen.get(message, (-math.inf, 0))
            if now - last >= 5.0:
                self.feed.event("mavsdk_log", level=level.name, message=message, repeated=skipped)
                self._log_seen[message] = (now, 0)
            else:
                self._log_seen[message] = (last, skipped + 1)
        return True  # never print: the screen belongs to the live table

    def _on_critical_sink(self, sink: FlightSink, err: Exception) -> None:
        self._faults.report(FaultEvent(Fault.SINK_FAILED, None, f"{type(sink).__name__}: {type(err).__name__}: {err}"))

    def _on_signal(self, sig: int) -> None:
        if self._faults.policy_running:
            self.feed.message("the fleet policy is running; it will finish and land the fleet", "bold yellow")
            return
        self._faults.report(FaultEvent(Fault.INTERRUPT, None, signal.Signals(sig).name))

    # --- connect ---------------------------------------------------------------------------
    async def connect(self) -> list[Vehicle]:
        """Open each distinct URL once and wait for every listed sysid; name the missing ones."""
        assert self._mavsdk is not None
        self._set_phase("connecting", 0.0)
        urls = list(dict.fromkeys(v.url for v in self.config.vehicles))
        for url in urls:
            try:
                await self._mavsdk.add_any_connection(url)
            except MavsdkConnectionError as err:
                raise UserError(f"cannot open connection {url}: {err}; is the port free and the URL right?") from None
        self.feed.event("connections", urls=urls)
        wanted = set(self._names)
        rates = self.options.rates(len(wanted))
        self.feed.event("telemetry_rates", ned_hz=rates[0], gps_hz=rates[1], attitude_hz=rates[2],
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
                    self.feed.event("ignored_system", sysid=sid, reason="not in the fleet file")
                    continue
                v = Vehicle(sid, self._names[sid], self._urls[sid], system, feed=self.feed, clock=self.clock)
                v.state.status = Status.CONNECTED
                self.vehicles[sid] = v
                self.feed.event("connected", sysid=sid, url=self._urls[sid])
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
                self.feed.event("connect_failed", missing=missing)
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
        self._set_phase("preflight")
        checks = await wait_until_ready([v.state for v in self._ordered()], self.config, self.options, self.clock,
                                        self._interrupted_on_ground)
        # Only vehicles about to arm get the show's failsafes (`failsafes.py`): the ready ones, if all are (or the
        # show goes on without the others); a refusal fails its preflight.
        goes_on = all(c.ok for c in checks) or self.options.policy is Policy.REFORM
        ready = [self.vehicles[c.sysid] for c in checks if c.ok]
        refused = await self._failsafes.apply(ready) if goes_on else {}
        for c in checks:
            c.problems.extend(refused.get(c.sysid, []))
            self.feed.event("preflight", sysid=c.sysid, ok=c.ok, problems=c.problems,
                            battery_pct=c.battery_pct, home_offset_m=c.home_offset_m)
            self.vehicles[c.sysid].state.status = Status.READY if c.ok else Status.FAILED
        await asyncio.gather(*(v.stop_health() for v in self.vehicles.values()))
        return checks

    def drop_before_show(self, failed: list[PreflightCheck]) -> None:
        """Vehicles that failed preflight stay on the ground, unarmed, and the show goes on without them."""
        for c in failed:
            self._flight.dropped[c.sysid] = f"preflight: {', '.join(c.problems)}"
            self.feed.event("dropped", sysids=[c.sysid], reason=self._flight.dropped[c.sysid], plan_t=None)
        self.feed.message(f"{', '.join(c.name for c in failed)} failed preflight and stay on the ground; the show "
                          "is re-drawn for the others", "bold yellow")

    def _interrupted_on_ground(self) -> None:
        """Before arming, Ctrl-C just stops (faults of vehicles on the ground wait for `fly`)."""
        if self._faults.interrupt_pending():
            raise FlightInterrupted("interrupted before anything was armed")

    async def refuse_preflight(self, checks: list[PreflightCheck]) -> None:
        """A failed preflight is a fault too: the policy decides (on the ground: disarm, nothing flies)."""
        bad = [c for c in checks if not c.ok]
        event = FaultEvent(Fault.PREFLIGHT, bad[0].sysid if len(bad) == 1 else None,
                           "; ".join(f"{c.name}: {', '.join(c.problems)}" for c in bad))
        self._faults.report(event)
        await self._carry_out(event)

    def start_state(self) -> StartState:
        """The vehicles' real origins and positions (show frame): the planner's input."""
        start = start_state([v.state for v in self._ordered()], self.config)
        self._origins = dict(zip(start.sysids, start.origins))  # of every vehicle, in the plan or not
        return start

    def _ordered(self) -> list[Vehicle]:
        return [self.vehicles[s] for s in self.config.sysids if s in self.vehicles]

    # --- flying ------------------------------------------------------------------------------
    async def fly(self, path: FlightPath, reformer: Reformer | None = None) -> FlightReport:
        """Arm, take off, follow `path`, land, disarm; on a fault, carry out the fleet policy.

        Under the `reform` policy a vehicle that drops out (`policy.DROP_OUTS`) is landed and the others
        fly on: `reformer` re-plans the rest of the show for them from where they hold (`_show`)."""
        missing = [s for s in path.sysids if s not in self.vehicles]
        if missing:
            raise UserError(f"the plan flies vehicles {missing} that are not connected; re-plan for this fleet")
        if self.options.policy is Policy.REFORM and reformer is None:
            self.options = replace(self.options, policy=Policy.STOP)
            self.feed.message("this flight has no formations to re-draw (a re-flown record): the stop policy "
                              "answers its faults", "yellow")
        self._flying = [self.vehicles[s] for s in path.sysids]  # the others stay on the ground, unarmed
        self._flight.flying = set(path.sysids)
        lights = Lights(self._flying, self.feed)
        self._stream = SetpointStream(self._flying, path, self.feed, self.clock, self.options.rate_hz,
                                      drag=self.config.airframe.drag, lead_s=self.config.airframe.lead_s,
                                      lights=lights)
        self._path = path
        self._origins = origins = {**self._origins, **path.origins}
        self._watchdog = Watchdog(self._ordered(), self._flight, self.options, self.feed, self._faults.report,
                                  SeparationMonitor(origins, self.config.limits.min_separation),
                                  self._stream.following, self.config.limits.tracking_allowance)
        self._responses = Responses(self.vehicles, self._flight, self._stream, path, origins, self.config.limits,
                                    self.options, self.feed)
        self._tasks.start("watchdog", self._watch())
        self._tasks.start("lights", lights.run())
        outcome = "completed"
        try:
            await self._show(path, reformer if self.options.policy is Policy.REFORM else None)
        except FaultStop as f:
            outcome = "interrupted" if f.event.fault is Fault.INTERRUPT else "aborted"
            await self._carry_out(f.event)
        finally:
            await self._tasks.stop()
            self._touchdowns.update([v.state for v in self._flying])
            await self._failsafes.restore(self._flying)
        return self._report(outcome)

    async def _show(self, path: FlightPath, reformer: Reformer | None) -> None:
        """The show's steps, each one for the vehicles still in it that have not done it yet: so after a
        drop-out the flow starts again at the top, with the show re-formed once all are up and in offboard,
        from the plan time where they were held. A drop-out while landing lands the rest as planned."""
        assert self._stream is not None and self._responses is not None
        reform_due = followed = False
        while True:
            try:
                await self._arm_all()
                await self._takeoff_all()
                await self._start_offboard()
                if not followed:
                    if reform_due:
                        assert reformer is not None
                        path = await self._reform(reformer)
                        reform_due = False
                    await self._follow(path)
                    followed = True
                await self._land()
                break
            except FaultStop as f:
                if reformer is None or not drops_out(Policy.REFORM, f.event, self._flight.in_show()):
                    raise
                await self._drop_out(f.event)
                reform_due = not followed
        if self._flight.dropped:
            await self._responses.settle()  # the dropped ones down and disarmed too

    async def _wait(self, done: Callable[[], bool], timeout_s: float, on_timeout: Callable[[], FaultEvent],
                    step: float = 0.05) -> None:
        deadline = self.clock() + timeout_s
        while not done():
            self._faults.raise_pending()
            if self.clock() > deadline:
                self._faults.report(on_timeout())
                self._faults.raise_pending()
            await asyncio.sleep(step)
        self._faults.raise_pending()

    async def _all(self, calls: dict[int, Callable[[], Awaitable[None]]], fault: Fault,
                   done: set[int] | None = None) -> None:
        """Run one command on many vehicles at once; the first refusal becomes `fault` (after all return).
        `done` collects the vehicles that carried it out."""
        results = await asyncio.gather(*(call() for call in calls.values()), return_exceptions=True)
        for sid, err in zip(calls, results):
            if isinstance(err, BaseException) and not isinstance(err, CommandFailed):
                raise err
        for sid, err in zip(calls, results):
            if isinstance(err, CommandFailed):
                self.vehicles[sid].state.status = Status.REFUSED
                self.vehicles[sid].state.faults.append(str(err))
                self._faults.report(FaultEvent(fault, sid, str(err)))
            elif done is not None:
                done.add(sid)
        self._faults.raise_pending()

    def _set_phase(self, name: str, progress: float | None = None) -> None:
        """Tell the feed on every change of phase, and of progress at most every PROGRESS_EVERY_S."""
        if progress is not None:
            self._progress = progress
        now = self.clock()
        if name != self._phase or now - self._phase_told >= PROGRESS_EVERY_S:
            self._phase, self._phase_told = name, now
            self.feed.phase(name, self._progress)

    def _in_show(self) -> list[Vehicle]:
        """The vehicles still flying the show, in the plan's order."""
        show = self._flight.in_show()
        return [v for v in self._flying if v.sysid in show]

    def _to_do(self, step: str) -> list[Vehicle]:
        """The vehicles in the show that have not done `step` yet."""
        return [v for v in self._in_show() if v.sysid not in self._sent[step]]

    async def _arm_all(self) -> None:
        vs = self._to_do("arm")
        if not vs:
            return
        self._set_phase("arming", 0.0)
        self._faults.raise_pending()

        async def arm(v: Vehicle) -> None:
            for attempt in range(self.options.arm_tries):
                try:
                    await v.arm()
                    v.state.status = Status.ARMED
                    return
                except CommandFailed:
                    if attempt == self.options.arm_tries - 1:
                        raise
                    await asyncio.sleep(0.5)

        await self._all({v.sysid: (lambda v=v: arm(v)) for v in vs}, Fault.ARM_REFUSED, self._sent["arm"])

    async def _takeoff_all(self) -> None:
        """PX4 takeoff, each vehicle straight up to the height of its first hover point in the plan; then
        wait for every vehicle of the show to be up there."""
        assert self._path is not None
        altitudes = dict(zip(self._path.sysids, map(float, self._path.takeoff_altitudes)))
        vs = self._in_show()
        tol = self.options.takeoff_tolerance_m

        def up(v: Vehicle) -> bool:
            return v.state.ned is not None and -v.state.ned[2] >= altitudes[v.sysid] - tol

        if all(v.sysid in self._sent["takeoff"] and up(v) for v in vs) or self._sent["offboard"]:
            return  # all up already (after a drop-out), or long gone on from there
        self._set_phase("takeoff")
        new = self._to_do("takeoff")
        await self._all({v.sysid: (lambda v=v: v.set_takeoff_altitude(altitudes[v.sysid])) for v in new},
                        Fault.TAKEOFF_FAILED)
        await self._all({v.sysid: v.takeoff for v in new}, Fault.TAKEOFF_FAILED, self._sent["takeoff"])
        for v in new:
            v.state.status = Status.TAKEOFF

        def grounded(v: Vehicle) -> bool:
            return v.state.ned is None or -v.state.ned[2] < TAKEOFF_CLIMBED_M

        async def again(v: Vehicle) -> None:
            doing = v.state.doing()
            self.feed.event("takeoff_again", sysid=v.sysid, doing=doing)
            self.feed.message(f"{v.state.name} did not climb: take-off again ({doing})", "yellow")
            if not v.state.armed:  # PX4 disarms a vehicle that stays on the ground (COM_DISARM_PRFLT)
                await v.arm()
            await v.takeoff()

        def slowest() -> FaultEvent:
            low = [v for v in vs if not up(v)]
            return FaultEvent(Fault.TAKEOFF_FAILED, low[0].sysid,
                              f"{len(low)} vehicle(s) not at take-off height after "
                              f"{self.options.takeoff_timeout_s:g} s; {low[0].state.name} "
                              f"(asked for {altitudes[low[0].sysid]:.1f} m): {low[0].state.doing()}")

        start, timeout = self.clock(), self.options.takeoff_timeout_s
        await self._wait(lambda: all(up(v) for v in vs) or self.clock() >= start + TAKEOFF_RETRY_S, timeout, slowest)
        stuck = [v for v in new if grounded(v)]
        if stuck:  # they get a whole take-off time from their second command
            await self._all({v.sysid: (lambda v=v: again(v)) for v in stuck}, Fault.TAKEOFF_FAILED)
        else:
            timeout -= self.clock() - start
        await self._wait(lambda: all(up(v) for v in vs), timeout, slowest)

    async def _start_offboard(self) -> None:
        """Stream setpoints (the plan's first hover), then switch each vehicle to offboard."""
        assert self._stream is not None and self._path is not None
        vs = self._to_do("offboard")
        if not vs:
            return
        self._set_phase("offboard")
        if not self._sent["offboard"]:
            self._tasks.start("setpoints", self._stream.run())
            self._stream.follow([v.sysid for v in vs])
            await asyncio.sleep(self.options.pre_stream_s)  # PX4 wants setpoints before the switch
        self._faults.raise_pending()
        await self._all({v.sysid: v.start_offboard for v in vs}, Fault.OFFBOARD_REFUSED, self._sent["offboard"])
        for v in vs:
            v.state.status = Status.OFFBOARD

    async def _follow(self, path: FlightPath) -> None:
        assert self._stream is not None
        now = self.clock()
        self._stream.plan_clock.run(now, path.start, 1.0, stop_at=path.end)
        self._flight.following_since = now
        span = max(path.end - path.start, 1e-9)
        while not self._stream.plan_clock.reached(self.clock()):
            self._faults.raise_pending()
            t = self._stream.plan_clock(self.clock())[0]
            self._set_phase(path.phase_at(t), (t - path.start) / span)
            for v in self._flying:
                if v.sysid in self._stream.following():
                    v.state.status = Status.FOLLOWING
            await asyncio.sleep(0.05)
        self._flight.following_since = None
        self._set_phase("settling", 1.0)

    async def _land(self) -> None:
        """Fly each vehicle of the show down to the ground over its home once it has settled on the plan's
        last hover, hand it to PX4's Land there; then disarm them."""
        assert self._stream is not None
        stream = self._stream
        vs = self._in_show()

        async def land(ready: list[int]) -> None:
            for sid in ready:
                stream.release(sid)
            await self._all({sid: self.vehicles[sid].land for sid in ready}, Fault.COMMAND_FAILED, self._sent["land"])
            for sid in ready:
                self.vehicles[sid].state.status = Status.LANDING

        await land_when_settled(self._to_do("land"), self.clock, self.feed, land, self._faults.raise_pending,
                                descents=stream)
        self._set_phase("landing")
        await self._wait(lambda: all(v.state.on_ground for v in vs), self.options.land_timeout_s,
                         lambda: FaultEvent(Fault.COMMAND_FAILED, next(v.sysid for v in vs if not v.state.on_ground),
                                            "not landed in time"))
        await disarm_landed(vs, self._flight.lost, self.clock, self.feed)

    # --- drop-outs ---------------------------------------------------------------------------
    async def _drop_out(self, event: FaultEvent) -> None:
        """A vehicle (or a pair) out of the show: the plan's clock stops, so the others hold where they
        are, and the policy lands it; the show is re-formed for the others at the next step."""
        assert self._stream is not None and self._responses is not None
        t = self._stream.plan_clock.freeze(self.clock())
        self._flight.following_since = None
        response, text = self._responses.decide(event)
        self._decisions.append(text)
        for sid in event.vehicles:
            self._flight.dropped[sid] = event.describe()
        left = sorted(self._flight.in_show())
        self.feed.event("dropped", sysids=sorted(event.vehicles), reason=event.describe(), plan_t=round(t, 3),
                        left=left)
        names = ", ".join(self.vehicles[s].state.name for s in sorted(event.vehicles))
        self.feed.message(f"{names} out of the show; {len(left)} vehicles go on", "bold yellow")
        await self._responses.drop(response, event.vehicles, t)
        for sid in event.vehicles:
            if not self.vehicles[sid].state.on_ground:
                self.vehicles[sid].state.status = Status.DROPPED
        if not self._tasks.alive("dropouts"):
            self._tasks.start("dropouts", self._responses.land_dropped())

    def _show_position(self, v: Vehicle) -> np.ndarray | None:
        """Where a vehicle is held (its setpoint), else where it is, in the show frame."""
        ned = v.state.setpoint if v.state.setpoint is not None else v.state.ned
        return None if ned is None else ned_to_enu(np.asarray(ned, float), self._origins[v.sysid])

    async def _reform(self, reformer: Reformer) -> FlightPath:
        """The show re-planned for the vehicles left, from where they hold; the stream flies it from its start.
        A re-plan that cannot be made or fails its check is a fleet fault: the policy lands everyone."""
        assert self._stream is not None and self._responses is not None
        t = self._stream.plan_clock(self.clock())[0]
        flying = self._in_show()
        dropped = {s: p for s in self._flight.dropped
                   if not self.vehicles[s].state.on_ground and (p := self._show_position(self.vehicles[s])) is not None}
        positions = np.array([self._show_position(v) for v in flying], float).reshape(-1, 3)
        self._set_phase("re-forming")
        started = self.clock()
        result = await asyncio.to_thread(reformer, ReformRequest(t, [v.sysid for v in flying], positions, dropped))
        seconds = round(self.clock() - started, 3)
        if result.path is None or result.plan is None:
            self._faults.report(FaultEvent(Fault.REFORM_FAILED, None, result.reason))
            self._faults.raise_pending()
        assert result.path is not None and result.plan is not None
        self.feed.replan(result.plan)
        self.feed.event("reformed", vehicles=[v.sysid for v in flying], dropped=sorted(self._flight.dropped),
                        from_plan_t=round(t, 3), seconds=seconds, **result.detail)
        self.feed.message(f"show re-formed for {len(flying)} vehicles in {seconds:.2f} s", "bold yellow")
        self._path = result.path
        self._stream.fly(result.path)
        self._responses.fly_on(self._stream, result.path)
        return result.path

    # --- watchdog and policy ---------------------------------------------------------------
    async def _watch(self) -> None:
        """10 Hz: where vehicles touched down, and what the watchdog finds wrong."""
        assert self._watchdog is not None
        while True:
            self._touchdowns.update([v.state for v in self._flying])
            self._watchdog.check(self.clock())
            await asyncio.sleep(0.1)

    async def _carry_out(self, event: FaultEvent) -> None:
        """Decide with the policy, then do it to the end (`responses.py`); later faults are only told."""
        self._faults.policy_started()
        self._flight.following_since = None
        t_fault = self._stream.plan_clock.freeze(self.clock()) if self._stream is not None else None
        responses = self._responses or Responses(self.vehicles, self._flight, None, None, {}, self.config.limits,
                                                 self.options, self.feed)
        if self._sent["offboard"] and not self._tasks.alive("setpoints"):
            responses.fly_on(None, None)  # the stream died: PX4's own modes fly them now
        response, text = responses.decide(event)
        self._decisions.append(text)
        self._set_phase("policy")
        await responses.carry_out(response, event.vehicles, t_fault)
        self._faults.policy_finished()

    def _report(self, outcome: str) -> FlightReport:
        landed = sorted(s for s, v in self.vehicles.items() if v.state.on_ground and not v.state.armed)
        unaccounted = sorted(set(self.vehicles) - set(landed))
        stream = self._stream
        streamed: dict[str, float] = {}
        if stream is not None and stream.durations:
            late, took = np.asarray(stream.lateness) * 1000, np.asarray(stream.durations) * 1000
            streamed = {"ticks": float(stream.ticks), "late_ticks": float(stream.late_ticks),
                        "rate_hz": self.options.rate_hz, "late_p99_ms": float(np.percentile(late, 99)),
                        "late_max_ms": float(late.max()), "tick_p99_ms": float(np.percentile(took, 99)),
                        "tick_max_ms": float(took.max())}
        return FlightReport(outcome=outcome, faults=list(self._faults.log), decisions=list(self._decisions),
                            landed=landed, unaccounted=unaccounted, streamed=streamed,
                            dropped=dict(self._flight.dropped), failed_sinks=list(self.feed.failed))
