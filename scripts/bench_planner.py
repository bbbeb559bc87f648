"""Benchmark the planner: plan and check 70, 300 and 1000 vehicles (target: 1000 in under 5 s).

Each case: N vehicles on a 5 m ground grid, one dense N-point formation (a jittered grid about 4 m
apart), the full show (takeoff, transit, hold, return, land) sampled at 10 Hz, then the safety check.
Reported: seconds for the assignment, the trajectories (timing, sampling, layer repair) and the
safety check, the total of `plan_show`, and the size of the plan.

    .venv/bin/python scripts/bench_planner.py [--sizes 70 300 1000] [--planes vertical horizontal] [--repeat 1]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from rich.console import Console
from rich.table import Table

from clipswarm_gcs.fleet_file import FleetConfig
from clipswarm_gcs.formation.types import Formation
from clipswarm_gcs.planning.planner import plan_show
from clipswarm_gcs.sitl.section import sitl_fleet_config


def case(n: int, plane: str) -> tuple[FleetConfig, Formation]:
    rng = np.random.default_rng(n)
    side = int(np.ceil(np.sqrt(n)))
    cells = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n]
    canvas = (cells + 0.5 + rng.uniform(-0.1, 0.1, (n, 2))) * (100 / side)
    size = 4.0 * side
    show = {"plane": plane, "size": size, "altitude": size / 2 + 10 if plane == "vertical" else 30.0}
    # The README's setup: homes 5 m apart, the 3 m minimum alone checked (no tracking allowance).
    fleet = sitl_fleet_config({"sitl": {"kind": "fake", "count": n, "spacing": 5.0}, "show": show,
                               "limits": {"tracking_allowance": 0.0}})
    return fleet, Formation(positions=canvas, prompt="a grid", score=0.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[70, 300, 1000])
    parser.add_argument("--planes", nargs="+", default=["vertical", "horizontal"])
    parser.add_argument("--repeat", type=int, default=1, help="runs per case; the fastest is reported")
    args = parser.parse_args()

    table = Table(title="planner benchmark (seconds)")
    for col in ("vehicles", "plane", "assignment", "trajectories", "safety check", "total", "samples", "show s",
                "layers", "safe"):
        table.add_column(col, justify="right")
    for plane in args.planes:
        for n in args.sizes:
            config, shape = case(n, plane)
            runs = []
            for _ in range(args.repeat):
                stages: dict[str, float] = {}
                t0 = time.perf_counter()
                plan = plan_show(config, [shape], timings=stages)
                runs.append((time.perf_counter() - t0, stages))
            total, stages = min(runs, key=lambda r: r[0])
            table.add_row(str(n), plane, *(f"{stages[k]:.3f}" for k in ("assignment", "trajectories", "safety")),
                          f"{total:.3f}", str(len(plan.positions)), f"{plan.duration:.0f}",
                          str(max(p.layers for p in plan.phases)), "yes" if plan.safety.ok else "NO")
    Console(width=140).print(table)


if __name__ == "__main__":
    main()
