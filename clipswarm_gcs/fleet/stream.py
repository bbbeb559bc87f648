"""The one setpoint stream: every flying vehicle's setpoint, from the plan, once per tick.

`PlanPath` is a `Plan` as the stream flies it (its active vehicles, in their own NED
frames, between the first and the last hover); `PlanClock` maps mission time to plan
time (running, frozen, or running back when the fleet goes home along the plan);
`SetpointStream` is the single asyncio task that sends them all on absolute deadlines
and measures its own jitter, and tells `Lights` the plan's light at the time it flies.

PX4 follows a moving setpoint late even with full feed-forward (PX4 SITL's shows with the drag
term: 0.1 s; see `fleet_file.Airframe.lead_s`). So the stream sends the plan's state `lead_s` of
mission time ahead of the reference, along the plan clock: running, the plan at t + lead; running back, at t - lead;
frozen or holding, the point itself. The vehicle is meant to be at the reference, so that is
the setpoint its tracking error (and the watchdog) is measured from; the record keeps what was
sent, with the reference's plan time beside it.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from clipswarm_gcs.colour import Colour
from clipswarm_gcs.fleet.events import FlightSink
from clipswarm_gcs.fleet.lights import Lights
from clipswarm_gcs.fleet.vehicle import Vehicle
from clipswarm_gcs.planning.types import Plan


class FlightPath(Protocol):
    """What the manager needs of a plan: every vehicle's local-NED state at a plan time."""

    sysids: list[int]
    start: float  # plan time at which the vehicles hover after take-off
    end: float  # plan time at which they hover over their homes, ready to land
    takeoff_altitudes: np.ndarray  # (N,) metres above home of each vehicle's first hover point
    origins: dict[int, np.ndarray]  # every vehicle's NED origin (its home) in the show frame

    def ned_state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, 3) positions, velocities and accelerations in each vehicle's own NED, rows as `sysids`."""
        ...

    def phase_at(self, t: float) -> str: ...

    def light_at(self, t: float) -> Colour:
        """The light every flying vehicle shows at plan time `t`."""
        ...

    def still_until(self, t: float) -> float:
        """The earliest plan time from which no vehicle moves up to `t` (used to skip holds)."""
        ...

    def positions_enu(self, times: np.ndarray, sysids: Sequence[int]) -> np.ndarray: ...


class PlanPath:
    """A `Plan` as the manager flies it: its active vehicles, from the first hover to the last.

    PX4 flies the take-off and landing phases itself (straight up to, and down from, each
    vehicle's hover point over its home); offboard setpoints cover everything in between.
    """

    def __init__(self, plan: Plan) -> None:
        self.plan = plan
        rows = np.flatnonzero(plan.active)
        self._rows = rows
        self.sysids = [plan.sysids[i] for i in rows]
        phases = plan.phases
        self.start = phases[0].t_end if phases and phases[0].name == "takeoff" else 0.0
        self.end = phases[-1].t_start if phases and phases[-1].name == "land" else plan.duration
        pos, _ = plan.state_at(self.start)
        self.takeoff_altitudes = pos[rows, 2] - plan.homes[rows, 2]
        step = np.abs(np.diff(plan.positions[:, rows], axis=0)).max(axis=(1, 2)) if len(plan.positions) > 1 \
            else np.zeros(0)
        self._moving = np.flatnonzero(step > 1e-4)  # sample k moves towards sample k + 1

        self.origins = {sid: plan.homes[i] for i, sid in enumerate(plan.sysids)}
        self._row_of = {sid: i for i, sid in enumerate(plan.sysids)}

    def ned_state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        pos, vel, acc = self.plan.ned_at(t)
        return pos[self._rows], vel[self._rows], acc[self._rows]

    def positions_enu(self, times: np.ndarray, sysids: Sequence[int]) -> np.ndarray:
        """(S, n, 3) show-frame positions of some vehicles at plan times."""
        pos, _ = self.plan.sample(np.asarray(times, float))
        return pos[:, [self._row_of[s] for s in sysids]]

    def phase_at(self, t: float) -> str:
        return self.plan.phase_at(t).name

    def light_at(self, t: float) -> Colour:
        return self.plan.light_at(t)

    def still_until(self, t: float) -> float:
        hz = self.plan.sample_hz
        k = int(math.floor(t * hz + 1e-9))
        if t * hz - k > 1e-9 and np.isin(k, self._moving):
            return t  # inside a moving stretch
        before = self._moving[self._moving < k]
        first_still = int(before[-1]) + 1 if before.size else 0
        return min(t, max(first_still / hz, self.start))


class PlanClock:
    """Plan time as a function of mission time: frozen, running, or running back."""

    def __init__(self, t_plan: float) -> None:
        self._anchor_mission = 0.0
        self._anchor_plan = t_plan
        self._rate = 0.0
        self._stop_at: float | None = None

    def run(self, now: float, t_from: float, rate: float = 1.0, stop_at: float | None = None) -> None:
        self._anchor_mission, self._anchor_plan, self._rate, self._stop_at = now, t_from, rate, stop_at

    def freeze(self, now: float) -> float:
        t = self(now)[0]
        self.run(now, t, 0.0)
        return t

    def __call__(self, now: float) -> tuple[float, float]:
        """(plan time, its rate): the rate scales the plan's velocities (negative: running back)."""
        t = self._anchor_plan + self._rate * (now - self._anchor_mission)
        if self._stop_at is not None and (t - self._stop_at) * self._rate >= 0:
            return self._stop_at, 0.0
        return t, self._rate

    def reached(self, now: float) -> bool:
        return self(now)[1] == 0.0

    def ahead(self, now: float, lead_s: float) -> tuple[float, float]:
        """(plan time, rate) `lead_s` of mission time from now on the present course: where the clock
        will be by then (running: ahead, clamped at its stop; running back: behind; frozen: here)."""
        return self(now + lead_s)


_STILL = [0.0, 0.0, 0.0]


@dataclass
class Descent:
    """A setpoint sinking from (n, e, d) since `since` at `speed` m/s to `below` m under the ground, or
    paused at d: how a vehicle is flown down to the ground (`SetpointStream.descend`)."""

    n: float
    e: float
    d: float
    since: float
    speed: float
    below: float
    paused: bool = False

    def depth(self, now: float) -> float:
        return self.d if self.paused else min(self.d + self.speed * (now - self.since), self.below)

    def setpoint(self, now: float) -> tuple[list[float], list[float]]:
        """(position, velocity) to send at `now`: still sinking, with a downward velocity, past the ground."""
        return [self.n, self.e, self.depth(now)], [0.0, 0.0, 0.0 if self.paused else self.speed]

    def pause(self, now: float, paused: bool, vehicle_d: float | None = None) -> None:
        """Stop sinking, or sink on from where it stopped. A vehicle follows its sinking setpoint some tenths
        of a metre above it, so a pause holds it at the higher of the two (`vehicle_d`: its own down
        position): held at the setpoint, it would sink on to it."""
        if paused != self.paused:
            d = self.depth(now)
            self.d = min(d, vehicle_d) if paused and vehicle_d is not None else d
            self.since, self.paused = now, paused


class SetpointStream:
    """Sends every streamed vehicle its setpoint once per tick, on absolute deadlines.

    A vehicle is either following the plan (at the shared `PlanClock`), holding a
    fixed point, descending to the ground, or not streamed (handed to a PX4 mode such
    as Land). A late tick is not made up: the next deadline is the next one in the future. The vehicles
    that follow the plan are sent its state `lead_s` ahead (see above) and are given
    its light at the reference's plan time (`lights`).
    """

    def __init__(self, vehicles: Sequence[Vehicle], path: FlightPath, feed: FlightSink,
                 clock: Callable[[], float], rate_hz: float, drag: float = 0.0, lead_s: float = 0.0,
                 lights: Lights | None = None) -> None:
        self._vehicles = list(vehicles)
        self._by_sysid = {v.sysid: v for v in self._vehicles}
        self._index = {sid: i for i, sid in enumerate(path.sysids)}
        self._path = path
        self._feed = feed
        self._clock = clock
        self.period = 1.0 / rate_hz
        self._drag = drag  # acceleration sent = the plan's + drag * velocity (see fleet_file.Airframe)
        self._lead_s = lead_s  # s of mission time the setpoint sent runs ahead of the reference
        self._lights = lights
        self.plan_clock = PlanClock(path.start)
        self._holds: dict[int, Sequence[float]] = {}
        self._descents: dict[int, Descent] = {}
        self._following: set[int] = set()
        self.ticks = 0
        self.late_ticks = 0
        self.lateness: list[float] = []  # how late each tick started (s): the loop's jitter
        self.durations: list[float] = []  # how long each tick took (s)

    def fly(self, path: FlightPath) -> None:
        """Fly another path (the show re-formed for the vehicles left): its vehicles follow it, held at its
        start until the plan clock runs."""
        self._path = path
        self._index = {sid: i for i, sid in enumerate(path.sysids)}
        self.plan_clock = PlanClock(path.start)
        self.follow(path.sysids)

    def follow(self, sysids: Sequence[int]) -> None:
        for sid in sysids:
            self._holds.pop(sid, None)
            self._descents.pop(sid, None)
            self._following.add(sid)

    def hold(self, sysid: int, ned: Sequence[float]) -> None:
        self._following.discard(sysid)
        self._descents.pop(sysid, None)
        self._holds[sysid] = ned

    def descend(self, sysid: int, speed_m_s: float, below_m: float) -> bool:
        """Fly a vehicle straight down from its setpoint at `speed_m_s`, on to `below_m` under the
        ground: the position loop keeps it over the point all the way, and a setpoint that goes on
        sinking with a downward velocity is what PX4's land detector takes for a landing. False (and
        nothing done) for a vehicle that has had no setpoint: there is no point to keep it over."""
        state = self._by_sysid[sysid].state
        if state.setpoint is None:
            return False
        n, e, d = state.setpoint
        self._following.discard(sysid)
        self._holds.pop(sysid, None)
        self._descents[sysid] = Descent(n, e, d, self._clock(), speed_m_s, below_m)
        return True

    def pause_descent(self, sysid: int, paused: bool) -> None:
        """Stop a descending vehicle's setpoint sinking (`paused`: it has drifted off its point, and
        would touch down there) or let it sink on."""
        descent, ned = self._descents.get(sysid), self._by_sysid[sysid].state.ned
        if descent is not None:
            descent.pause(self._clock(), paused, None if ned is None else ned[2])

    def release(self, sysid: int) -> None:
        """Stop streaming to a vehicle (a PX4 mode flies it now): it has no setpoint to be off from."""
        self._following.discard(sysid)
        self._holds.pop(sysid, None)
        self._descents.pop(sysid, None)
        state = self._by_sysid[sysid].state
        state.setpoint = state.error_m = None

    def streamed(self, sysid: int) -> bool:
        return sysid in self._following or sysid in self._holds or sysid in self._descents

    def descending(self, sysid: int) -> bool:
        """On its way down to the ground over its home (`descend`)."""
        return sysid in self._descents

    def following(self) -> set[int]:
        return set(self._following)

    def tick(self) -> None:
        now = self._clock()
        t_plan, _ = self.plan_clock(now)
        if self._following:  # a plan flown at `rate` has velocities times rate, accelerations times rate^2
            t_sent, rate = self.plan_clock.ahead(now, self._lead_s)
            pos, vel, acc = self._path.ned_state(t_sent)
            vel = vel * rate
            pos_rows, vel_rows, acc_rows = pos.tolist(), vel.tolist(), (acc * rate * rate + self._drag * vel).tolist()
            ref_rows = self._path.ned_state(t_plan)[0].tolist() if t_sent != t_plan else pos_rows
            if self._lights is not None:
                self._lights.want(self._following, self._path.light_at(t_plan))
        times: list[float] = []
        sids: list[int] = []
        plan_ts: list[float] = []
        neds: list[list[float]] = []
        vels: list[list[float]] = []
        accs: list[list[float]] = []
        for v in self._vehicles:
            sid = v.sysid
            if sid in self._following:
                i = self._index[sid]
                ned, vv, aa, tp, meant = pos_rows[i], vel_rows[i], acc_rows[i], t_plan, ref_rows[i]
            elif sid in self._holds:
                ned, vv, aa, tp = self._holds[sid], _STILL, _STILL, math.nan
                meant = ned
            elif sid in self._descents:
                (ned, vv), aa, tp = self._descents[sid].setpoint(now), _STILL, math.nan
                meant = ned  # it is meant to sink: no tracking error to speak of once down
            else:
                continue
            v.send_setpoint(ned, vv, aa, 0.0, meant)
            times.append(self._clock())
            sids.append(sid)
            plan_ts.append(tp)
            neds.append(ned)
            vels.append(vv)
            accs.append(aa)
        if sids:
            self._feed.setpoints(times, sids, plan_ts, neds, vels, accs)
        self.ticks += 1

    async def run(self) -> None:
        deadline = self._clock()
        while True:
            started = self._clock()
            self.tick()
            self.lateness.append(started - deadline)
            self.durations.append(self._clock() - started)
            deadline += self.period
            delay = deadline - self._clock()
            if delay < 0:
                self.late_ticks += 1
                deadline += math.ceil(-delay / self.period) * self.period
                delay = deadline - self._clock()
            await asyncio.sleep(delay)
