"""The fleet policy's decision on a fault, carried out to the end: nobody is left in the air if it
can be helped.

How each action is flown: a healthy vehicle on the plan holds by freezing its setpoint, and lands
(or returns) by flying the plan's path home with the others, then landing over its home; the
faulty vehicle, and any vehicle not on the plan, gets PX4's Hold, Land or Return mode. A PX4
landing waits (in Hold) while another airborne vehicle is below it within the minimum separation,
e.g. in a vertical formation. Last, every reachable airborne vehicle is landed and disarmed.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Awaitable, Callable

import numpy as np

from clipswarm_gcs.fleet.events import FlightFeed
from clipswarm_gcs.fleet.flight_state import FlightState
from clipswarm_gcs.fleet.landing import disarm_landed, land_when_settled
from clipswarm_gcs.fleet.options import FlightOptions
from clipswarm_gcs.fleet.policy import Action, FaultEvent, Response, respond
from clipswarm_gcs.fleet.stream import FlightPath, SetpointStream
from clipswarm_gcs.fleet.vehicle import Status, Vehicle
from clipswarm_gcs.fleet_file import Limits
from clipswarm_gcs.frames import ned_to_enu


class Responses:
    """Carries out one decision; `stream` and `path` are None before anything streams (preflight) or once
    the stream has stopped. `origins`: every vehicle's NED origin in the show frame."""

    def __init__(self, vehicles: dict[int, Vehicle], flight: FlightState, stream: SetpointStream | None,
                 path: FlightPath | None, origins: dict[int, np.ndarray], limits: Limits, options: FlightOptions,
                 feed: FlightFeed) -> None:
        self._vehicles = vehicles
        self._flight = flight
        self._lost = flight.lost
        self._origins = origins
        self._stream = stream
        self._path = path
        self._limits = limits
        self._options = options
        self._feed = feed
        self._clock = feed.now
        self._waiting_to_land: set[int] = set()
        self._blocked_by: dict[int, list[int]] = {}
        self._landing_sent: set[int] = set()

    def fly_on(self, stream: SetpointStream | None, path: FlightPath | None) -> None:
        """The flight goes on with another path (the show re-formed), or without a stream (it stopped)."""
        self._stream, self._path = stream, path

    def decide(self, event: FaultEvent) -> tuple[Response, str]:
        """The policy's response to `event` given the fleet's state now, told to the feed; and its text."""
        vs = self._vehicles
        response = respond(self._options.policy, event, vehicles=set(vs), airborne=self._airborne(),
                           armed={s for s, v in vs.items() if v.state.armed},
                           reachable={s for s in vs if s not in self._lost}, show=self._flight.in_show())
        text = f"{self._options.policy.value} policy on {response.reason}: {response.summary()}"
        self._feed.event("policy", policy=self._options.policy.value, reason=response.reason,
                         now={s: a.value for s, a in response.now.items()},
                         then={s: a.value for s, a in response.then.items()})
        self._feed.message(text, "bold yellow")
        return response, text

    async def carry_out(self, response: Response, faulty: set[int], t_fault: float | None) -> None:
        """`now`, then (once the first to land are down, after the hold time) `then`, then land everyone."""
        await self._apply(response.now, faulty, t_fault)
        if response.then:
            first = {s for s, a in response.now.items() if a in (Action.LAND, Action.RETURN)}
            t_end = self._clock() + self._options.policy_hold_s
            deadline = self._clock() + self._options.land_timeout_s
            while self._clock() < deadline:
                settled = all(self._vehicles[s].state.on_ground or s in self._lost or s in self._waiting_to_land
                              for s in first)
                if settled and self._clock() >= t_end:
                    break
                await asyncio.sleep(0.1)
            await self._apply(response.then, faulty, t_fault)
        await self.settle()

    async def drop(self, response: Response, faulty: set[int], t_fault: float | None) -> None:
        """`reform`'s `now`: the faulty vehicles are taken off the stream and handed to PX4 to land (once
        nobody is below them), those on the ground disarmed; `land_dropped` sees them down meanwhile."""
        await self._apply(response.now, faulty, t_fault)

    async def land_dropped(self) -> None:
        """While the show goes on: land each dropped vehicle once its way down is free, and disarm it on
        the ground if PX4 did not (a background task of the flight, until it ends)."""
        done: set[int] = set()
        while True:
            await self._land_when_clear()
            down = [self._vehicles[s] for s in self._flight.dropped
                    if s not in done and self._vehicles[s].state.on_ground]
            if down:
                done.update(v.sysid for v in down)
                await disarm_landed(down, self._lost, self._clock, self._feed)
            await asyncio.sleep(0.2)

    def _airborne(self) -> set[int]:
        return {sid for sid, v in self._vehicles.items() if v.state.airborne}

    async def _apply(self, actions: dict[int, Action], faulty: set[int], t_fault: float | None) -> None:
        stream = self._stream

        def on_plan(sid: int) -> bool:
            return (stream is not None and stream.streamed(sid) and not stream.descending(sid) and sid not in faulty
                    and sid not in self._lost)

        homeward = [s for s, a in actions.items() if a in (Action.LAND, Action.RETURN) and on_plan(s)]
        calls: dict[int, Callable[[], Awaitable[None]]] = {}
        for sid, act in actions.items():
            v = self._vehicles[sid]
            if sid in self._lost:
                self._release(sid)  # nothing reaches it; its own failsafe flies it
                continue
            if stream is not None and stream.descending(sid):
                continue  # coming down over its home already: held or sent home it would climb again
            if act is Action.NONE or sid in homeward:
                continue
            if act is Action.HOLD:
                if on_plan(sid):
                    stream.hold(sid, v.state.setpoint or v.state.ned)
                else:
                    self._release(sid)
                    calls[sid] = v.hold
                v.state.status = Status.HOLDING
            elif act is Action.LAND:
                self._release(sid)
                self._waiting_to_land.add(sid)  # `_land_when_clear` sends Land once nobody is below it
                calls[sid] = v.hold
                v.state.status = Status.HOLDING
            elif act is Action.RETURN:
                self._release(sid)
                calls[sid] = v.return_to_launch
                v.state.status = Status.RETURNING
            elif act is Action.DISARM:
                calls[sid] = v.disarm
        await self._run_calls(calls)
        await self._land_when_clear()
        if homeward:
            await self._fly_home(homeward, t_fault)
            await self._land_when_clear()

    def _release(self, sid: int) -> None:
        if self._stream is not None:
            self._stream.release(sid)

    async def _run_calls(self, calls: dict[int, Callable[[], Awaitable[None]]]) -> None:
        results = await asyncio.gather(*(c() for c in calls.values()), return_exceptions=True)
        for sid, r in zip(calls, results):
            if isinstance(r, BaseException):
                self._feed.event("command_failed", sysid=sid, error=str(r))
                self._feed.message(f"vehicle {sid}: {r}", "red")

    def _show_position(self, sid: int) -> np.ndarray | None:
        ned = self._vehicles[sid].state.ned
        if ned is None or sid not in self._origins:
            return None
        return ned_to_enu(np.asarray(ned), self._origins[sid])

    def _below(self, sid: int) -> list[int]:
        """Airborne vehicles under `sid` closer than the minimum separation sideways: its way down."""
        me = self._show_position(sid)
        if me is None:
            return []
        out = []
        for other in self._airborne() - {sid}:
            p = self._show_position(other)
            if p is not None and p[2] < me[2] and np.hypot(*(p[:2] - me[:2])) < self._limits.min_separation:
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
                    self._feed.event("land_delayed", sysid=sid, below=blockers)
                    self._feed.message(f"vehicle {sid} holds: {blockers} below it", "yellow")
            else:
                ready.append(sid)
        for sid in ready:
            self._waiting_to_land.discard(sid)
            self._landing_sent.add(sid)
            self._vehicles[sid].state.status = Status.LANDING
        await self._run_calls({sid: self._vehicles[sid].land for sid in ready})

    async def _fly_home(self, sysids: list[int], t_fault: float | None) -> None:
        """Take these vehicles along the plan to a hover over their homes, then land them.

        The plan is collision-free as a whole at every plan time, so running its clock back
        to the first hover (or on to the last) for all of them together stays collision-free
        among them; stretches where nobody moves are skipped. Of the two ways, the one that
        keeps farther from the vehicles that stay behind (held, faulty, lost) is taken, or the
        shorter one if both keep the checked separation from them (on to the end comes down to
        the low hover over home, and from there to the ground under offboard as a show ends;
        back to the first hover, PX4's Land comes down from it, straight over home too).
        """
        assert self._stream is not None and self._path is not None
        path, stream, clock = self._path, self._stream, self._clock
        t = t_fault if t_fault is not None else stream.plan_clock.freeze(clock())
        staying = [s for s in self._airborne() if s not in sysids]
        options = [(path.still_until(t), path.start, -1.0), (t, path.end, 1.0)]
        scored = [(self._clearance(sysids, staying, a, b), a, b, r) for a, b, r in options]
        clear = self._limits.checked_separation
        clearance, t_from, target, rate = max(scored, key=lambda x: (min(x[0], clear), -abs(x[2] - x[1])))
        for sid in sysids:
            stream.follow([sid])
            self._vehicles[sid].state.status = Status.GOING_HOME
        stream.plan_clock.run(clock(), t_from, rate, stop_at=target)
        self._feed.event("homeward", sysids=sysids, from_plan_t=round(t_from, 3), to_plan_t=target,
                         clearance_m=round(clearance, 3), staying=staying)
        if clearance < self._limits.min_separation:
            self._feed.message(f"going home passes {clearance:.1f} m from vehicles {staying}", "bold red")
        deadline = clock() + abs(target - t_from) + 30.0
        while not stream.plan_clock.reached(clock()) and clock() < deadline:
            await self._land_when_clear()  # those waiting to land (e.g. held in PX4 Hold) need not wait for these
            await asyncio.sleep(0.05)

        async def land(ready: list[int]) -> None:
            for sid in ready:
                self._release(sid)
                self._waiting_to_land.add(sid)
            await self._land_when_clear()

        down_to_ground = stream if target == path.end else None  # from the low hover, as a show ends
        await land_when_settled([self._vehicles[s] for s in sysids if s not in self._lost], clock, self._feed, land,
                                descents=down_to_ground)

    def _clearance(self, moving: list[int], staying: list[int], t_from: float, t_to: float) -> float:
        """Closest approach of `moving` (flying the plan from t_from to t_to) to where `staying` are now."""
        assert self._path is not None
        fixed = [p for p in (self._show_position(s) for s in staying) if p is not None]
        if not fixed or t_from == t_to:
            return math.inf
        times = np.linspace(t_from, t_to, max(2, int(abs(t_to - t_from) * 10)))
        pos = self._path.positions_enu(times, moving)  # (S, n, 3)
        d = np.linalg.norm(pos[:, :, None, :] - np.asarray(fixed)[None, None], axis=-1)
        return float(d.min())

    async def settle(self) -> None:
        """Land every reachable airborne vehicle (those whose link came back too), then disarm."""
        deadline = self._clock() + self._options.land_timeout_s
        while self._clock() < deadline:
            up = [s for s in self._airborne() if s not in self._lost]
            for sid in up:
                v = self._vehicles[sid]
                streamed = self._stream is not None and self._stream.streamed(sid)
                if not streamed and sid not in self._waiting_to_land and \
                        v.state.mode not in ("LAND", "RETURN_TO_LAUNCH") and sid not in self._landing_sent:
                    self._landing_sent.add(sid)  # e.g. its link came back: bring it down too
                    self._feed.event("policy_land", sysid=sid, reason=f"airborne in mode {v.state.mode}")
                    self._waiting_to_land.add(sid)
            await self._land_when_clear()
            if not up:
                break
            await asyncio.sleep(0.2)
        await disarm_landed([v for v in self._vehicles.values() if v.state.on_ground], self._lost, self._clock,
                            self._feed)
