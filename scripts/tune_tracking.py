"""Limits against tracking on the calibrated fake: how long the show, how far off the plan.

    python scripts/tune_tracking.py [--fleet sitl/fleet-px4.yaml] [--formation FILE]
        [--acc 3 2 1.5] [--jerk 5 3 2] [--drag 1.0] [--lead 0 0.1]

Plans the show for each (max_acceleration, max_jerk) pair, streams it as `fly` does (20 Hz, with
acceleration and drag feed-forward, `--lead` s ahead of the reference) through the fake's PX4
model and prints the show's length against the first pair's and the worst tracking error of any
vehicle from the reference: the mean model's, and with the wander the mean over the seeds of each
seed's worst and the worst of them. The model is the one the
fidelity test checks against PX4 SITL (scripts/fidelity.py).
"""

from __future__ import annotations

import argparse
import itertools
import random
from pathlib import Path

import numpy as np

from clipswarm_gcs.formation.types import Formation
from clipswarm_gcs.pipeline import load_fleet
from clipswarm_gcs.planning.planner import plan_show
from clipswarm_gcs.sitl.fidelity import fly_stream, plan_streams

ROOT = Path(__file__).resolve().parent.parent


def worst_error(plan, drag: float, lead_s: float, seed: int | None) -> float:
    worst = 0.0
    for i, s in enumerate(plan_streams(plan, drag, lead_s)):
        flown = fly_stream(s, rng=None if seed is None else random.Random(f"{seed}:{i}"))
        ref = np.stack([np.interp(s.telemetry[:, 0], s.setpoints[:, 0], s.reference[:, k]) for k in range(3)], 1)
        worst = max(worst, float(np.linalg.norm(flown - ref, axis=1).max()))
    return worst


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fleet", type=Path, default=ROOT / "sitl" / "fleet-px4.yaml")
    parser.add_argument("--formation", type=Path, default=ROOT / "tests" / "data" / "px4-sitl" / "diamond-5" / "formation.json")
    parser.add_argument("--acc", type=float, nargs="+", default=[3.0, 2.0, 1.5])
    parser.add_argument("--jerk", type=float, nargs="+", default=[5.0, 3.0, 2.0])
    parser.add_argument("--drag", type=float, nargs="+", default=[0.0, 1.0])
    parser.add_argument("--lead", type=float, nargs="+", default=[0.1], help="s the setpoints are sent ahead")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2],
                        help="fly each plan with the fake's wander seeded so (worst over them); none: the mean model")
    args = parser.parse_args()
    fleet = load_fleet(args.fleet)
    formation = Formation.load(args.formation)
    print("| max_acceleration | max_jerk | drag feed-forward | lead (s) | show (s) | vs first "
          "| worst tracking, mean model (m) | with wander: mean of the seeds' worst (m) | worst seed (m) |")
    print("|---|---|---|---|---|---|---|---|---|")
    first = None
    for acc, jerk, drag, lead in itertools.product(args.acc, args.jerk, args.drag, args.lead):
        limits = fleet.limits.model_copy(update={"max_acceleration": acc, "max_jerk": jerk})
        plan = plan_show(fleet.model_copy(update={"limits": limits}), [formation])
        first = first or plan.duration
        mean_model = worst_error(plan, drag, lead, None)
        wander = [worst_error(plan, drag, lead, seed) for seed in args.seeds] or [float("nan")]
        print(f"| {acc:g} | {jerk:g} | {drag:g} | {lead:g} | {plan.duration:.1f} | {plan.duration / first:.2f} | "
              f"{mean_model:.2f} | {sum(wander) / len(wander):.2f} | {max(wander):.2f} |", flush=True)


if __name__ == "__main__":
    main()
