"""Touchdowns from the low hover on the calibrated fake with its wander: how far from home, by rule.

    python scripts/tune_landing.py [--seeds 200] [--first-seed 0]

Each seeded vehicle hovers 1.2 m over home (10 s, for its wander to build up); then the fleet's own
`land_when_settled` lands it on a simulated clock: it waits for the vehicle to settle, flies it down
with the stream's sinking setpoint (`stream.Descent`, 20 Hz, 0.1 s of latency each way between the
ground station and the vehicle) and pauses the descent while it is pushed off its point. "straight"
is the same with the pause left out (the setpoint sinks on). Prints the touchdowns' distance from
home (mean, 90th and 99th percentile, worst, how many past 0.5 m) and the time from the settle's start to the ground. The vehicle
model is the one the fidelity test holds against PX4 SITL (scripts/fidelity.py).
"""

from __future__ import annotations

import argparse
import asyncio
import math
import random
from types import SimpleNamespace

import numpy as np

from clipswarm_gcs.fleet.events import FlightSink
from clipswarm_gcs.fleet.landing import land_when_settled
from clipswarm_gcs.fleet.stream import Descent
from clipswarm_gcs.fleet.vehicle import VehicleState
from clipswarm_gcs.sitl.fake.dynamics import ControlParams, DelayLine, Multicopter, Target

HOVER_M = 1.2
HOVER_S = 10.0
STEP_S = 0.01
RATE_S = 0.05
LATENCY_S = 0.1


class Hover:
    """One simulated vehicle on the low hover and the ground station's view of it, on a clock of its own;
    also the `Descents` that fly it down (straight: never paused)."""

    def __init__(self, seed: int, straight: bool) -> None:
        self.vehicle = Multicopter(rng=random.Random(seed))
        self.vehicle.pos = [0.0, 0.0, -HOVER_M]
        self.state = VehicleState(sysid=1, name="hover", landed="IN_AIR", setpoint=(0.0, 0.0, -HOVER_M))
        self.straight = straight
        self.t = self.next_send = 0.0
        self.descent: Descent | None = None
        self._line, self._params = DelayLine(LATENCY_S), ControlParams()
        self._seen: list[tuple[tuple[float, ...], tuple[float, ...]]] = []  # (position, velocity), one a step

    def descend(self, sysid: int, speed_m_s: float, below_m: float) -> bool:
        self.descent = Descent(0.0, 0.0, -HOVER_M, self.t, speed_m_s, below_m)
        return True

    def pause_descent(self, sysid: int, paused: bool) -> None:
        if self.descent is not None and not self.straight:
            self.descent.pause(self.t, paused, self.state.ned[2])

    async def sleep(self, seconds: float) -> None:
        """Fly `seconds` on: setpoints at 20 Hz, telemetry seen LATENCY_S late."""
        end = self.t + seconds
        while self.t < end - 1e-9:
            v = self.vehicle
            self._seen.append((tuple(v.pos), tuple(v.vel)))
            pos, vel = self._seen[max(0, len(self._seen) - 1 - round(LATENCY_S / STEP_S))]
            self.state.ned, self.state.vel = pos, vel
            self.state.landed = "ON_GROUND" if v.on_ground and self.descent is not None else "IN_AIR"
            if self.t >= self.next_send:
                self.next_send += RATE_S
                ned, sink = self.descent.setpoint(self.t) if self.descent else ([0.0, 0.0, -HOVER_M], [0.0] * 3)
                self._line.push(Target(position=tuple(ned), velocity=tuple(sink), acceleration=(0.0, 0.0, 0.0)), self.t)
            v.step(STEP_S, self._line.at(self.t), self._params)
            self.t += STEP_S


def touchdown(seed: int, straight: bool) -> tuple[float, float]:
    """(distance from home at touchdown, seconds from the settle's start to the ground) of one vehicle."""
    hover = Hover(seed, straight)

    async def land() -> None:
        await hover.sleep(HOVER_S)

        async def handed(ready: list[int]) -> None:  # PX4's Land would take it the rest of the way: sink on
            return None

        await land_when_settled([SimpleNamespace(sysid=1, state=hover.state)], lambda: hover.t, FlightSink(), handed,
                                descents=hover, sleep=hover.sleep)
        while not hover.vehicle.on_ground:
            await hover.sleep(STEP_S)

    asyncio.run(land())
    return math.hypot(hover.vehicle.pos[0], hover.vehicle.pos[1]), hover.t - HOVER_S


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=200, help="vehicles (seeded wanders) per rule")
    parser.add_argument("--first-seed", type=int, default=0, help="the first of their seeds")
    args = parser.parse_args()
    print("| descent | touchdown from home: mean (m) | 90 % (m) | 99 % (m) | worst (m) | past 0.5 m "
          "| settle to ground: mean (s) |")
    print("|---|---|---|---|---|---|---|")
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    for straight in (True, False):
        runs = np.array([touchdown(seed, straight) for seed in seeds])
        away = runs[:, 0]
        print(f"| {'straight' if straight else 'paused'} | {away.mean():.2f} | {np.percentile(away, 90):.2f} | "
              f"{np.percentile(away, 99):.2f} | {away.max():.2f} | {int((away > 0.5).sum())} of {len(away)} | "
              f"{runs[:, 1].mean():.1f} |", flush=True)


if __name__ == "__main__":
    main()
