"""Landing over home: waiting for each vehicle to settle on its low hover, then down to the ground.

PX4's land mode comes straight down from wherever it is switched on, but holds the point loosely.
Commanded as soon as the plan's clock reached the landing point, while vehicles were still
catching up with their setpoints ~1 m away, PX4 SITL touched down 1.3-2.6 m from home. Switched
on over a settled 1.2 m hover it still drifted 0.1-0.8 m (true; 0.05-0.5 m by its own estimate)
in the 3-6 s it took to reach the ground, while nothing moved once down: touchdowns 0.2-0.95 m from
home (true). So the plan descends under offboard to a low hover over each home; each vehicle,
once near that point and nearly still for a moment (or after a timeout, since a vehicle that
cannot settle must still come down), is flown on down under offboard, at PX4's own landing speed
(MPC_LAND_SPEED), by a setpoint that keeps sinking below the ground: its position loop holds it
over home to the ground, and PX4's land detector (a descent asked for, none made, low thrust)
then reports it landed. A vehicle pushed off its point on the way down (heading more than
`DRIFT_PAUSE_M` off) stops sinking until it is back within `DRIFT_RESUME_M`, so that it does not
touch down where the push left it; near the ground, or `DRIFT_WAIT_S` after the settle timeout,
it sinks on regardless. Then it is handed to PX4's Land, which on the ground disarms (and which
lands it from wherever it is should the land detector not have fired in time). Each one goes on
its own: a hover wanders (PX4 SITL: 0.2-1 m off a still setpoint), so a settled vehicle kept
waiting for the others would have drifted off again by the time it lands.

What remains is PX4's own estimate: in SIH it was 0.1-0.55 m off the truth on the ground (GPS
without RTK), and no ground station can steer out an error it cannot see.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Awaitable, Callable, Sequence
from typing import Protocol

from clipswarm_gcs.fleet.events import FlightSink
from clipswarm_gcs.fleet.vehicle import CommandFailed, Status, Vehicle, VehicleState

SETTLE_RADIUS_M = 0.3
"""Horizontal distance from its hover setpoint within which a vehicle counts as over home."""
SETTLE_SPEED_M_S = 0.3
"""Speed below which a vehicle counts as still (PX4 SITL's hover wander moves at ~0.25 m/s)."""
SETTLE_HOLD_S = 0.5
"""How long a vehicle has to stay near and still. On the fake, which wanders as PX4 SITL does,
0.3 m / 0.3 m/s / 0.5 s touched down closer to home (0.28 m mean, 40 seeded hovers) than
0.3 m / 0.2 m/s / 1 s (0.35 m: more of them time out) or landing at once (0.44 m)."""
SETTLE_TIMEOUT_S = 15.0
"""Longest wait for the slowest vehicle; then they land anyway."""
TOUCHDOWN_SPEED_M_S = 0.7
"""Speed of the offboard descent from the hover to the ground: PX4's MPC_LAND_SPEED, and above
the 0.3 m/s (1.1 x LNDMC_Z_VEL_MAX) PX4's land detector needs to see a descent asked for. On the
fake with wander, 0.7 m/s touched down 0.30 m from home (mean, 40 seeded hovers; 0.50 m at most),
0.5 m/s 0.32 m (0.58 m)."""
TOUCHDOWN_BELOW_M = 0.5
"""How far under the ground the descending setpoint goes on to, so that the thrust winds down."""
TOUCHDOWN_GRACE_S = 3.0
"""How long after the descent should have reached the ground PX4's Land takes over anyway."""
STEP_S = 0.05
"""How often the wait looks at the vehicles: every setpoint tick at 20 Hz."""
DRIFT_PAUSE_M = 0.35
"""How far off its point (horizontally) a descending vehicle stops sinking, judged where it will be
`DRIFT_LOOKAHEAD_S` on. On the fake with wander (`scripts/tune_landing.py --first-seed 200 --seeds
600`: seeded hovers at 1.2 m, seeds the rule was not chosen on), pausing past 0.35 m, sinking on
within 0.25 m, looking 0.5 s ahead and pausing down to 0.1 m of height touched down 0.19 m from home
(mean; 90 % within 0.30 m, 99 % within 0.42 m, 1 of 600 past 0.5 m) against 0.22 m (0.34 m, 0.51 m,
7 of 600) for 0.3 m / 0.2 m / 0.2 m on the position alone, and 0.29 m (0.50 m, 0.65 m, 62 of 600)
sinking straight down; 6.7 s from the settle's start to the ground against 4.8 s. A pause holds the
vehicle where it is, not at its setpoint, which it follows some tenths of a metre above (held
there, it sank on)."""
DRIFT_LOOKAHEAD_S = 0.5
"""How far ahead a descent judges where its vehicle is drifting: at 0.7 m/s down and 0.2-0.3 m/s of
push, read on the position alone the last half metre is sunk before the pause can answer (the
telemetry and the setpoint are each some 0.1 s late)."""
DRIFT_RESUME_M = 0.25
"""How near its point a paused vehicle has to come back (where it is heading) to sink on."""
DRIFT_FLOOR_M = 0.1
"""Height under which a vehicle sinks on however far off: too near the ground to hover."""
DRIFT_WAIT_S = 15.0
"""How long after the settle timeout a descent may still pause: a vehicle that could not settle starts
down at the timeout, and touches down nearer home waiting on the way for a moment back on its point
(on the fake with wander, one that timed out 0.44 m off came straight down 0.67 m from home)."""


class Descents(Protocol):
    """What flies vehicles down to the ground (`stream.SetpointStream`)."""

    def descend(self, sysid: int, speed_m_s: float, below_m: float) -> bool:
        """Start flying it down; False if it cannot be (it has no setpoint to sink from)."""
        ...

    def pause_descent(self, sysid: int, paused: bool) -> None: ...


def hover_offset(state: VehicleState) -> tuple[float, float] | None:
    """(horizontal distance from the setpoint, speed) of a vehicle, None without both."""
    if state.ned is None or state.vel is None or state.setpoint is None:
        return None
    return (math.hypot(state.ned[0] - state.setpoint[0], state.ned[1] - state.setpoint[1]),
            math.sqrt(sum(v * v for v in state.vel)))


def drift_offset(state: VehicleState) -> float | None:
    """Horizontal distance from the setpoint of where the vehicle will be `DRIFT_LOOKAHEAD_S` on at its
    present velocity; None without position, velocity and setpoint."""
    if state.ned is None or state.vel is None or state.setpoint is None:
        return None
    return math.hypot(state.ned[0] + state.vel[0] * DRIFT_LOOKAHEAD_S - state.setpoint[0],
                      state.ned[1] + state.vel[1] * DRIFT_LOOKAHEAD_S - state.setpoint[1])


class Settling:
    """Since when each vehicle has been near its setpoint and still; settled after `hold_s` of it."""

    def __init__(self, radius_m: float = SETTLE_RADIUS_M, speed_m_s: float = SETTLE_SPEED_M_S,
                 hold_s: float = SETTLE_HOLD_S) -> None:
        self.radius_m, self.speed_m_s, self.hold_s = radius_m, speed_m_s, hold_s
        self._since: dict[int, float] = {}

    def update(self, sysid: int, offset: tuple[float, float] | None, now: float) -> bool:
        """Feed one vehicle's (distance, speed) at `now`; True once it has settled."""
        if offset is None or offset[0] > self.radius_m or offset[1] > self.speed_m_s:
            self._since.pop(sysid, None)
            return False
        return now - self._since.setdefault(sysid, now) >= self.hold_s


async def land_when_settled(vehicles: Sequence[Vehicle], clock: Callable[[], float], feed: FlightSink,
                            land: Callable[[list[int]], Awaitable[None]], check: Callable[[], None] = lambda: None,
                            timeout_s: float = SETTLE_TIMEOUT_S, descents: Descents | None = None,
                            sleep: Callable[[float], Awaitable[object]] = asyncio.sleep) -> None:
    """Fly each vehicle down to the ground (`descents`) as soon as it has settled on its setpoint, the
    rest at the timeout, pausing its descent while it is pushed off its point, and hand it to `land`
    (sysids) once on the ground (or once its descent is overdue); without `descents`, or if it cannot
    fly one down, hand it to `land` at once. Tell the feed of each one. `land` is awaited on every step,
    with the vehicles that got down since the last (often none), so that it can look after others
    meanwhile; `check` runs on every step too (the flight's fault check: it may raise to stop the wait).
    Steps are `sleep(STEP_S)` apart (`scripts/tune_landing.py` passes a simulation's)."""
    rule = Settling()
    start = clock()
    waiting = {v.sysid: v for v in vehicles}
    descending: dict[int, tuple[Vehicle, float]] = {}  # sysid -> (vehicle, when it is due on the ground)
    paused: dict[int, float] = {}  # sysid -> since when its descent has been paused
    flown_down: set[int] = set()  # those `descents` flies down (the rest go to `land` at once)
    while True:
        check()
        now = clock()
        timed_out = now - start > timeout_s
        no_pausing = now - start > timeout_s + DRIFT_WAIT_S
        for sid, v in list(waiting.items()):
            offset = hover_offset(v.state)
            if rule.update(sid, offset, now) or timed_out:
                del waiting[sid]
                feed.event("settled", sysid=sid, settled=not timed_out, waited_s=round(now - start, 2),
                           offset_m=None if offset is None else round(offset[0], 3))
                if descents is None or not descents.descend(sid, TOUCHDOWN_SPEED_M_S, TOUCHDOWN_BELOW_M):
                    descending[sid] = (v, now)  # to `land` at once: PX4's Land brings it down from where it is
                    continue
                v.state.status = Status.LANDING
                height = -v.state.ned[2] if v.state.ned is not None else 0.0
                descending[sid] = (v, now + max(height, 0.0) / TOUCHDOWN_SPEED_M_S + TOUCHDOWN_GRACE_S)
                flown_down.add(sid)
        if descents is not None:
            for sid, (v, due) in descending.items():
                if sid not in flown_down:
                    continue
                ned = v.state.ned
                off = None  # how far off its point, where it is high enough to hover and there is time to wait
                if ned is not None and -ned[2] > DRIFT_FLOOR_M and not no_pausing:
                    off = drift_offset(v.state)
                if off is not None and off > DRIFT_PAUSE_M:
                    if sid not in paused:
                        paused[sid] = now
                        descents.pause_descent(sid, True)
                        feed.event("descent_paused", sysid=sid, offset_m=round(off, 3))
                elif sid in paused and (off is None or off <= DRIFT_RESUME_M):
                    descending[sid] = (v, due + now - paused.pop(sid))  # what it has not sunk is still to come
                    descents.pause_descent(sid, False)
        down = [sid for sid, (v, due) in descending.items()
                if v.state.on_ground or (now >= due and sid not in paused)]
        for sid in down:
            del descending[sid]
        await land(down)
        if not waiting and not descending:
            return
        await sleep(STEP_S)


class Touchdowns:
    """Tells once per vehicle where it touched down: its horizontal distance from home.

    A vehicle's home is the origin of its local NED frame, so the distance is that of its
    position from the NED origin."""

    def __init__(self, feed: FlightSink) -> None:
        self._feed = feed
        self._flew: set[int] = set()
        self._down: set[int] = set()

    def update(self, states: Sequence[VehicleState]) -> None:
        for s in states:
            if s.airborne:
                self._flew.add(s.sysid)
            elif s.on_ground and s.sysid in self._flew and s.sysid not in self._down and s.ned is not None:
                self._down.add(s.sysid)
                self._feed.event("touchdown", sysid=s.sysid, distance_m=round(math.hypot(s.ned[0], s.ned[1]), 3),
                                 ned=[round(x, 3) for x in s.ned])


async def disarm_landed(vehicles: Sequence[Vehicle], lost: set[int], clock: Callable[[], float],
                        feed: FlightSink) -> None:
    """PX4 disarms by itself a moment after touching down; disarm any that did not (and can be reached)."""
    deadline = clock() + 4.0
    while any(v.state.armed for v in vehicles) and clock() < deadline:
        await asyncio.sleep(0.1)
    for v in vehicles:
        if v.state.armed and v.sysid not in lost:
            try:
                await v.disarm()
            except CommandFailed as err:
                feed.event("command_failed", sysid=v.sysid, error=str(err))
        if not v.state.armed:
            v.state.status = Status.LANDED
