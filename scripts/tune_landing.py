"""Touchdowns from the low hover on the calibrated fake with its wander: how far from home, by rule.

    python scripts/tune_landing.py [--seeds 40]

Each seeded vehicle hovers 1.2 m over home (10 s, for its wander to build up), waits to settle
(`fleet/landing.py`'s radius, speed, hold and timeout), then is flown down at TOUCHDOWN_SPEED_M_S
by a sinking setpoint, as the fleet flies it, with 0.1 s of latency each way between the ground
station and the vehicle and setpoints at 20 Hz. "straight" sinks without stopping; "paused"
stops sinking past DRIFT_PAUSE_M off the point until back within DRIFT_RESUME_M (not below
DRIFT_FLOOR_M, not from DRIFT_WAIT_S after the settle timeout). Prints the touchdowns' distance from home (mean,
90th percentile, worst) and the time from the settle's start to the ground. The vehicle model is
the one the fidelity test holds against PX4 SITL (scripts/fidelity.py).
"""

from __future__ import annotations

import argparse
import math
import random

import numpy as np

from clipswarm_gcs.fleet.landing import (DRIFT_FLOOR_M, DRIFT_PAUSE_M, DRIFT_RESUME_M, DRIFT_WAIT_S, SETTLE_HOLD_S,
                                         SETTLE_RADIUS_M, SETTLE_SPEED_M_S, SETTLE_TIMEOUT_S, TOUCHDOWN_BELOW_M,
                                         TOUCHDOWN_SPEED_M_S)
from clipswarm_gcs.sitl.fake.dynamics import ControlParams, DelayLine, Multicopter, Target

HOVER_M = 1.2
STEP_S = 0.01
RATE_S = 0.05
LATENCY_S = 0.1


def touchdown(seed: int, paused: bool) -> tuple[float, float]:
    """(distance from home at touchdown, seconds from the settle's start to the ground) of one vehicle."""
    vehicle = Multicopter(rng=random.Random(seed))
    vehicle.pos = [0.0, 0.0, -HOVER_M]
    line, params = DelayLine(LATENCY_S), ControlParams()
    seen: list[tuple[float, float, float]] = []  # (north, east, speed) telemetry, one a step
    t, next_send, depth = 0.0, 0.0, -HOVER_M
    start, since, descending, stopped = 10.0, None, False, False
    while not (descending and vehicle.on_ground):
        seen.append((vehicle.pos[0], vehicle.pos[1], math.sqrt(sum(v * v for v in vehicle.vel))))
        if t >= next_send:
            next_send += RATE_S
            n, e, speed = seen[max(0, len(seen) - 1 - round(LATENCY_S / STEP_S))]
            off, late = math.hypot(n, e), t - start > SETTLE_TIMEOUT_S
            if t >= start and not descending:
                since = (since if since is not None else t) if off <= SETTLE_RADIUS_M and speed <= SETTLE_SPEED_M_S \
                    else None
                descending = late or (since is not None and t - since >= SETTLE_HOLD_S)
            if descending and paused:
                no_pausing = t - start > SETTLE_TIMEOUT_S + DRIFT_WAIT_S
                if not no_pausing and off > DRIFT_PAUSE_M and -depth > DRIFT_FLOOR_M:
                    stopped = True
                elif no_pausing or off <= DRIFT_RESUME_M:
                    stopped = False
            sink = TOUCHDOWN_SPEED_M_S if descending and not (paused and stopped) else 0.0
            depth = min(depth + sink * RATE_S, TOUCHDOWN_BELOW_M)
            line.push(Target(position=(0.0, 0.0, depth), velocity=(0.0, 0.0, sink), acceleration=(0.0, 0.0, 0.0)), t)
        vehicle.step(STEP_S, line.at(t), params)
        t += STEP_S
    return math.hypot(vehicle.pos[0], vehicle.pos[1]), t - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=40, help="vehicles (seeded wanders) per rule")
    args = parser.parse_args()
    print("| descent | touchdown from home: mean (m) | 90 % (m) | worst (m) | settle to ground: mean (s) |")
    print("|---|---|---|---|---|")
    for paused in (False, True):
        runs = np.array([touchdown(seed, paused) for seed in range(args.seeds)])
        print(f"| {'paused' if paused else 'straight'} | {runs[:, 0].mean():.2f} | {np.percentile(runs[:, 0], 90):.2f} | "
              f"{runs[:, 0].max():.2f} | {runs[:, 1].mean():.1f} |", flush=True)


if __name__ == "__main__":
    main()
