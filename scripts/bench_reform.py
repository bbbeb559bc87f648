"""Benchmark re-forming a show: 12, 50, 100 and 200 vehicles, two lost mid-hold (target: 100 in under 1 s).

Each case: N vehicles on a 7.5 m ground grid, a show of two outline formations (a diamond, then a
circle, N points each, horizontal, 40 m north of the launch area, sized to keep the checked
separation with 10 % to spare), planned; then two vehicles of the diamond are lost half way through its hold and
the show is re-formed for the N - 2 left (`planning.reform.reform`): both formations re-laid on
their outlines, moved clear of the lost vehicles' columns, re-assigned, new trajectories from
where the vehicles are, and the safety check with the keep-out columns. Reported: seconds per
stage, the total, and whether the new plan passed its check.

`--sweep` instead counts how often a 12-vehicle show re-formed after a loss passes its check:
ten losses (five pairs, mid-transit and mid-hold) in four layouts (horizontal or upright shapes,
away from or over the launch area), the fleet held still or flying on.

`--records DIR ...` counts the same for shows flown on PX4 SITL (a folder with the record, its fleet
file and formation, as tests/data/px4-sitl/ holds them): every third vehicle lost at 30 % and 70 %
of each transit, approach, hold and return, the others held where the plan had them.

    .venv/bin/python scripts/bench_reform.py [--sizes 12 50 100 200] [--repeat 3] [--sweep]
    .venv/bin/python scripts/bench_reform.py --records tests/data/px4-sitl/diamond-5-ff tests/data/px4-sitl/diamond-12-ff
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table
from scipy.spatial import cKDTree

from clipswarm_gcs.fleet_file import FleetConfig
from clipswarm_gcs.formation.shapes import SHAPES, perimeter_points, place
from clipswarm_gcs.formation.types import CANVAS, Formation
from clipswarm_gcs.mission.record import MissionRecord
from clipswarm_gcs.pipeline import load_fleet
from clipswarm_gcs.planning.planner import plan_show
from clipswarm_gcs.planning.reform import Reform, reform
from clipswarm_gcs.planning.types import Plan
from clipswarm_gcs.sitl.section import sitl_fleet_config

STAGES = ("layout", "assignment", "trajectories", "safety")


def case(n: int) -> tuple[FleetConfig, list[Formation]]:
    shapes = [Formation(positions=place(perimeter_points(SHAPES[name].polygon, n, 0.1), 0.7 * CANVAS,
                                        np.full(2, CANVAS / 2)), prompt=f"a {name}", score=0.0)
              for name in ("diamond", "circle")]
    # Sized for the checked separation (5 m) and 10 % more between each shape's closest points.
    size = max(1.1 * 5.0 * np.ptp(f.positions, axis=0).max() / cKDTree(f.positions).query(f.positions, k=2)[0][:, 1].min()
               for f in shapes)
    side = int(np.ceil(np.sqrt(n))) * 7.5
    show = {"plane": "horizontal", "size": float(size), "altitude": 30.0, "center": [0.0, side + 20.0 + size / 2]}
    return sitl_fleet_config({"sitl": {"kind": "fake", "count": n}, "show": show}), shapes


def lose_two(plan: Plan, shapes: list[Formation], fleet: FleetConfig) -> Reform:
    hold = next(p for p in plan.phases if p.name == "hold")
    t = (hold.t_start + hold.t_end) / 2
    pos, vel = plan.state_at(t)
    lost = [len(plan.sysids) // 3, 2 * len(plan.sysids) // 3]
    keep = [i for i in range(len(plan.sysids)) if i not in lost]
    return reform(plan, shapes, t, [plan.sysids[i] for i in keep], pos[keep], vel[keep],
                  {plan.sysids[i]: pos[i] for i in lost}, fleet)


def sweep() -> Table:
    """How often a re-formed show passes its check: 12 vehicles (a 7.5 m grid) fly a diamond then a hexagon,
    36 m across; two are lost (five pairs) half way through the transit or the diamond's hold, the others
    held still or flying on at their plan speeds; the shapes stand 40 m north of the launch area, or over it."""
    table = Table(title="re-formed shows that pass their check (of 10)")
    for col in ("shape", "where", "held still", "flying on"):
        table.add_column(col, justify="right")
    pairs = [(3, 7), (0, 11), (5, 6), (1, 9), (2, 10)]
    for plane, north in (("horizontal", 40.0), ("vertical", 40.0), ("horizontal", 0.0), ("vertical", 0.0)):
        fleet = sitl_fleet_config({"sitl": {"kind": "fake", "count": 12},
                                   "show": {"plane": plane, "size": 36.0, "center": [0.0, north]}})
        shapes = [Formation(positions=place(perimeter_points(SHAPES[name].polygon, 12, 0.1), 0.7 * CANVAS,
                                            np.full(2, CANVAS / 2)), prompt=f"a {name}", score=0.0)
                  for name in ("diamond", "hexagon")]
        plan = plan_show(fleet, shapes)
        passed = {True: 0, False: 0}
        for name in ("transit", "hold"):
            phase = next(p for p in plan.phases if p.name == name)
            pos, vel = plan.state_at((phase.t_start + phase.t_end) / 2)
            for lost in pairs:
                keep = [i for i in range(12) if i not in lost]
                for moving in (False, True):
                    result = reform(plan, shapes, (phase.t_start + phase.t_end) / 2, [plan.sysids[i] for i in keep],
                                    pos[keep], vel[keep] if moving else 0 * vel[keep],
                                    {plan.sysids[i]: pos[i] for i in lost}, fleet)
                    passed[moving] += result.ok
        table.add_row(plane, f"{north:.0f} m north" if north else "over the launch area", str(passed[False]),
                      str(passed[True]))
    return table


def recorded(folders: list[Path]) -> Table:
    """How often a show flown on PX4 SITL re-forms after one loss: every third vehicle at 30 % and 70 % of each
    transit, approach, hold and return, the others held still on the plan."""
    table = Table(title="re-formed recorded shows that pass their check")
    for col in ("show", "vehicles", "passes", "first refusal"):
        table.add_column(col, justify="right")
    for folder in folders:
        plan = Plan.from_dict(MissionRecord.load(folder).plan or {})
        fleet, shapes = load_fleet(folder / "fleet.yaml"), [Formation.load(folder / "formation.json")]
        results = []
        for phase in (p for p in plan.phases if p.name in ("transit", "approach", "hold", "return")):
            for t in (phase.t_start + f * (phase.t_end - phase.t_start) for f in (0.3, 0.7)):
                pos, _ = plan.state_at(t)
                for lost in range(0, len(plan.sysids), 3):
                    keep = [i for i in range(len(plan.sysids)) if i != lost]
                    results.append(reform(plan, shapes, t, [plan.sysids[i] for i in keep], pos[keep],
                                          np.zeros_like(pos[keep]), {plan.sysids[lost]: pos[lost]}, fleet))
        refused = next((r.reason for r in results if not r.ok), "-")
        table.add_row(folder.name, str(len(plan.sysids)), f"{sum(r.ok for r in results)} of {len(results)}",
                      refused[:90])
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[12, 50, 100, 200])
    parser.add_argument("--repeat", type=int, default=3, help="runs per case; the fastest is reported")
    parser.add_argument("--sweep", action="store_true", help="instead: how often a 12-vehicle re-form passes")
    parser.add_argument("--records", type=Path, nargs="+", help="instead: how often these PX4 SITL shows re-form")
    args = parser.parse_args()
    if args.sweep or args.records:
        Console(width=160).print(sweep() if args.sweep else recorded(args.records))
        return

    table = Table(title="re-forming benchmark (seconds)")
    for col in ("vehicles", *STAGES, "total", "samples", "passes its check"):
        table.add_column(col, justify="right")
    for n in args.sizes:
        fleet, shapes = case(n)
        plan = plan_show(fleet, shapes)
        runs = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            result = lose_two(plan, shapes, fleet)
            runs.append((time.perf_counter() - t0, result))
        total, result = min(runs, key=lambda r: r[0])
        table.add_row(str(n), *(f"{result.timings.get(k, 0.0):.3f}" for k in STAGES), f"{total:.3f}",
                      str(len(result.plan.positions)) if result.plan else "-",
                      "yes" if result.ok else f"NO: {result.reason}")
    Console(width=160).print(table)


if __name__ == "__main__":
    main()
