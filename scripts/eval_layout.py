"""Lights on the outline: what re-placing the robots along the found contour changes, and what
searching with the lights drawing changes.

    python scripts/eval_layout.py                                  # Table 1's settings (~50 min)
    python scripts/eval_layout.py --population 400 --iterations 15 --threads 1  # reduced (~5 min)
    python scripts/eval_layout.py --population 200 --iterations 5 --drawings contour  # a quick check that it runs
    python scripts/eval_layout.py --param method=race --param budget=2000  # any SearchParams field

Runs the real search with the bundled scorer on the paper's nine prompts
(`eval_formations.PROMPTS`, 70 robots, spacing 0 as there) and on the demo's
8-robot "a diamond" (the demo fleet's spacing), once per drawing the scorer is
shown (`--drawings`: the paper's contour drawing, the lights-only one), then
`polish.choose_layout` with the same drawing. The search is the paper's
method (the one the README's layout table was measured with) with
`SearchParams`' defaults (warm start, Table 1) except what `--population`
(scaled as `SearchParams.scaled` does), `--iterations` and `--param` say
(`--param method=race` for the default search); the header names the method.
Prints a markdown table: IoU of the contour with the true shape (the
formation's own contour kind, as eval_formations judges it) for the search's
formation, the even layout and the polished even layout; the share of robots on the outline and the largest dark
stretch over the even spacing, for the search's formation (on its outline)
and the polished one (on the outline it draws itself; kept or not; nan where
it could not be made); which was kept; the steady scores of the found, even
and polished formations and the drawings the polish scored; and the project's
targets the polished formation misses: every robot on the outline where it
can hold them at the spacing ("on"), dark stretch <= 1.3 ("dark"), IoU not
lower than the found formation's by more than the judge's resolution
(`IOU_RESOLUTION`, "IoU").
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from eval_formations import PROMPTS
from clipswarm_gcs.formation.layout import (EVEN_STRETCH, IOU_RESOLUTION, formation_outline, largest_dark_stretch,
                                            on_outline_share, search_spacing, true_shape_iou)
from clipswarm_gcs.formation.params import DRAWINGS, SearchParams
from clipswarm_gcs.formation.polish import LayoutChoice, choose_layout
from clipswarm_gcs.formation.scorers.bundled import load_bundled
from clipswarm_gcs.formation.search import search
from clipswarm_gcs.formation.shapes import shape_named_in
from clipswarm_gcs.planning.geometry import required_spacing
from clipswarm_gcs.sitl.section import demo_fleet

DEMO_ROBOTS = 8
"""The demo fleet's vehicles (`sitl.section.demo_fleet()`), the robots of `make demo`'s "a diamond"."""
NAN3 = (float("nan"),) * 3


def measure(positions: np.ndarray, contour: str, shape: str) -> tuple[float, float, float]:
    """(IoU with the true shape, share on the outline, largest dark stretch / even spacing) of one formation."""
    outline = formation_outline(positions, contour)
    return (true_shape_iou(positions, shape, contour), on_outline_share(positions, outline),
            largest_dark_stretch(positions, outline))


def missed(before: tuple[float, float, float], after: tuple[float, float, float]) -> str:
    """The project's targets the re-placed formation misses, or "-" where it meets them all.

    Every outline here holds all its robots at the search's spacing (the
    demo diamond's ~160 units hold 13 at its ~11), so "on" asks for all.
    """
    if np.isnan(after[0]):
        return "not made"
    misses = [name for name, ok in (("on", after[1] == 1.0), ("dark", after[2] <= EVEN_STRETCH),
                                    ("IoU", after[0] >= before[0] - IOU_RESOLUTION)) if not ok]
    return ", ".join(misses) or "-"


def param(text: str) -> tuple[str, Any]:
    """`--param KEY=VALUE`: a SearchParams field and its value, typed as the field's default is (an int where
    the default is None: the budget)."""
    key, sep, value = text.partition("=")
    fields = {f.name: f for f in dataclasses.fields(SearchParams)}
    if not sep or key not in fields:
        raise argparse.ArgumentTypeError(f"{text!r} is not KEY=VALUE for a SearchParams field ({', '.join(fields)})")
    default = fields[key].default
    return key, value if isinstance(default, str) else int(value) if default is None else type(default)(value)


def cpu_name() -> str:
    """The CPU's model name, as lscpu gives it (AMX Xeon and AVX2 EPYC machines differ ~1.3x in speed)."""
    lines = Path("/proc/cpuinfo").read_text().splitlines() if Path("/proc/cpuinfo").exists() else []
    return next((line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")),
                platform.processor() or "unknown CPU")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--population", type=int, help="n, scaling b, k and r (default: the search's)")
    ap.add_argument("--iterations", type=int, help="default: the search's")
    ap.add_argument("--param", type=param, action="append", default=[], metavar="KEY=VALUE",
                    help="any other SearchParams field, e.g. method=paper (repeatable)")
    ap.add_argument("--robots", type=int, default=70, help="robots of the nine prompts' formations")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--drawings", default=",".join(DRAWINGS), help="drawings to search with, comma-separated")
    ap.add_argument("--precision", default="auto", help="the bundled scorer's precision: auto, fp32, bf16")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    scorer = load_bundled(args.precision, "cpu")
    demo = demo_fleet()
    runs = [(prompt, contour, args.robots, 0.0) for prompt, contour in PROMPTS]
    runs.append(("a diamond", "hull", DEMO_ROBOTS, required_spacing(demo.show, demo.limits)))
    rows = []
    for drawing in args.drawings.split(","):
        for prompt, contour, robots, spacing in runs:
            t = time.perf_counter()
            params = SearchParams.scaled(args.population, **{"method": "paper", **dict(args.param),
                                                             "iterations": args.iterations,
                                                             "robots": robots, "contour": contour,
                                                             "spacing": spacing, "drawing": drawing})
            found = search(prompt, scorer, params, seed=args.seed)
            searched = time.perf_counter() - t
            choice: LayoutChoice = choose_layout(found, scorer, search_spacing(found))
            shape = shape_named_in(prompt)
            assert shape is not None
            before = measure(found.positions, contour, shape)
            after = measure(choice.laid, contour, shape) if choice.laid is not None else NAN3
            even_iou = true_shape_iou(choice.even, shape, contour) if choice.even is not None else float("nan")
            rows.append(Row(f"{prompt} (m {robots})", contour, drawing, before, even_iou, after, choice, searched,
                            time.perf_counter() - t - searched))
            print(f"{drawing}: {prompt!r} m {robots}: kept {choice.kept} ({searched:.0f} s search, "
                  f"{rows[-1].polish_s:.0f} s layout) {choice.reason}", flush=True)

    print(f"\nbundled scorer ({scorer.precision}), seed {args.seed}, method {params.method}, warm start "
          f"{params.warm_start}, n {params.population}, {params.iterations} iterations, {args.threads} threads, "
          f"{cpu_name()}\n")
    print("| prompt | contour | drawing | IoU found | IoU even | IoU polished | on found | on polished | dark found "
          "| dark polished | kept | score found | score even | score polished | polish evals | missed | s search "
          "| s layout |")
    print("|" + "---|" * 18)
    for row in rows:
        print(row.markdown())
    for drawing in args.drawings.split(","):
        mine = [row for row in rows if row.drawing == drawing]
        print(f"\n{drawing}: even layout kept in {sum(row.choice.kept == 'outline' for row in mine)} of {len(mine)}; "
              f"targets met by the polished one in {sum(row.missed() == '-' for row in mine)} of {len(mine)}")


def score_text(score: float | None) -> str:
    return "-" if score is None else f"{score:+.3f}"


@dataclasses.dataclass
class Row:
    """One run of the table: the measures of the found and the polished formation, and the choice."""

    name: str
    contour: str
    drawing: str
    found: tuple[float, float, float]  # IoU, on, dark
    even_iou: float
    polished: tuple[float, float, float]
    choice: LayoutChoice
    search_s: float
    polish_s: float

    def missed(self) -> str:
        return missed(self.found, self.polished)

    def markdown(self) -> str:
        (i0, s0, d0), (i1, s1, d1), c = self.found, self.polished, self.choice
        return (f"| {self.name} | {self.contour} | {self.drawing} | {i0:.3f} | {self.even_iou:.3f} | {i1:.3f} "
                f"| {s0:.0%} | {s1:.0%} | {d0:.2f} | {d1:.2f} | {c.kept} | {c.search_score:+.3f} "
                f"| {score_text(c.even_score)} | {score_text(c.layout_score)} | {c.polish_evaluations} "
                f"| {self.missed()} | {self.search_s:.0f} | {self.polish_s:.0f} |")


if __name__ == "__main__":
    main()
