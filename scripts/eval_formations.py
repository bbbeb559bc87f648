"""End to end: does the search with the bundled model produce the shape the prompt names?

    python scripts/eval_formations.py                      # the bar: 9 prompts x 3 seeds, the default search
    python scripts/eval_formations.py --method paper       # the same with Algorithm 1 (50 iterations, n 1600)
    python scripts/eval_formations.py --method paper --iterations 15 --population 400 --seeds 1   # a quicker look

For each prompt and seed it runs the search (m = 70 and the search's other
defaults unless overridden: `--method`, `--budget`, and for `--method paper`
`--population` and `--iterations`), then takes the final formation's contour (hull,
or alpha where the prompt is listed with it), centres it and scales it to
area 1, and computes its IoU with every vocabulary shape (upright). A run
passes when the prompt's shape ranks first with IoU >= 0.88 (convex shapes)
or >= 0.7 (concave). Prints every run's IoU with every shape as it ends, a
table of all runs and the time per prompt;
`--figure` draws every final formation (failures titled in red). Each row
also gives the run's best score and the score of a clean drawing of the true
shape: below it, the search did not reach the shape; above it with a low IoU,
the search fooled the model.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from rich.console import Console
from rich.table import Table

from clipswarm_gcs.formation.params import SearchParams
from clipswarm_gcs.formation.render import Drawer
from clipswarm_gcs.formation.scorers.bundled import load_bundled
from clipswarm_gcs.formation.search import search
from clipswarm_gcs.formation.judge import contour_ious
from clipswarm_gcs.formation.shapes import SHAPES, perimeter_points, place, shape_named_in
from clipswarm_gcs.formation.types import CANVAS

PROMPTS: tuple[tuple[str, str], ...] = (
    ("a diamond", "hull"), ("a circle outline", "hull"), ("the contour of a drop", "hull"),
    ("the contour of a kite", "hull"), ("a hexagon", "hull"), ("a square", "hull"), ("a triangle", "hull"),
    ("a star", "alpha"), ("the contour of a house", "alpha"),
)
CONVEX_BAR, CONCAVE_BAR = 0.88, 0.7


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--method", default=SearchParams().method)
    ap.add_argument("--budget", type=int, help="evaluations per search (default: the method's own)")
    ap.add_argument("--iterations", type=int, default=50, help="--method paper only")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0, help="seeds run are first-seed ... first-seed + seeds - 1")
    ap.add_argument("--population", type=int, default=1600, help="--method paper only")
    ap.add_argument("--robots", type=int, default=70)
    ap.add_argument("--prompts", nargs="*", help="only these prompts (default: all nine)")
    ap.add_argument("--json", type=Path, help="also write every run's numbers here")
    ap.add_argument("--figure", type=Path, help="also draw every run's final formation into this PNG")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    scorer = load_bundled("fp32", "cpu")
    names = list(SHAPES)
    console = Console()
    settings = (f"n {args.population}, {args.iterations} iterations" if args.method == "paper"
                else f"budget {args.budget or 'default'}")
    table = Table(title=f"search with {scorer.id}, method {args.method}: m {args.robots}, {settings}")
    for col in ("prompt", "contour", "seed", "IoU true", "best rival", "rank", "pass", "score", "clean", "s"):
        table.add_column(col)
    runs, passed = [], 0
    prompts = [p for p in PROMPTS if not args.prompts or p[0] in args.prompts]
    for prompt, contour in prompts:
        true = shape_named_in(prompt)
        assert true is not None
        bar = CONVEX_BAR if SHAPES[true].convex else CONCAVE_BAR
        clean = clean_score(scorer, prompt, true, args.robots, contour)
        t0 = time.perf_counter()
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            t = time.perf_counter()
            paper = dict(population=args.population, iterations=args.iterations) if args.method == "paper" else {}
            params = SearchParams.scaled(**paper, robots=args.robots, contour=contour, method=args.method,
                                         budget=args.budget)
            formation = search(prompt, scorer, params, seed=seed)
            ious = contour_ious(formation.positions[None], contour)[0]
            order = np.argsort(-ious)
            rank = int(np.where(order == names.index(true))[0][0]) + 1
            rival = next(j for j in order if names[j] != true)
            own = float(ious[names.index(true)])
            ok = rank == 1 and own >= bar
            passed += ok
            dt = time.perf_counter() - t
            runs.append({"prompt": prompt, "contour": contour, "seed": seed, "true": true, "iou": own, "rank": rank,
                         "ious": {n: float(v) for n, v in zip(names, ious)}, "score": formation.score,
                         "clean_score": clean, "seconds": dt, "positions": formation.positions.tolist()})
            table.add_row(prompt, contour, str(seed), f"{own:.3f}", f"{names[rival]} {ious[rival]:.3f}", str(rank),
                          "yes" if ok else "[red]no[/]", f"{formation.score:+.3f}", f"{clean:+.3f}", f"{dt:.0f}")
            console.print(f"{prompt!r} seed {seed}: IoU {own:.3f}, rank {rank}, rival {names[rival]} "
                          f"{ious[rival]:.3f}, {dt:.0f} s", highlight=False)
            console.print("  IoU with every shape: " + ", ".join(f"{names[j]} {ious[j]:.3f}" for j in order),
                          highlight=False, soft_wrap=True)
        console.print(f"  time per prompt ({args.seeds} seeds): {time.perf_counter() - t0:.0f} s", highlight=False)
    console.print(table)
    console.print(f"passed {passed} of {len(runs)} runs (true shape first, IoU >= {CONVEX_BAR} convex / "
                  f"{CONCAVE_BAR} concave)")
    if args.json:
        args.json.write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "runs": runs}, indent=1))
    if args.figure:
        draw_runs(runs, args.seeds, args.figure)


def clean_score(scorer, prompt: str, shape: str, robots: int, contour: str) -> float:
    """The prompt's score for every robot evenly on the true outline, 70 % of the canvas across.

    A search whose best scores below this did not reach the shape (a search
    problem); one whose best scores above it while its IoU is low fooled the model.
    """
    pts = place(perimeter_points(SHAPES[shape].polygon, robots), 0.7 * CANVAS, np.full(2, CANVAS / 2))
    scorer.set_prompt(prompt)
    return float(scorer.score(Drawer(scorer.image_size, contour).draw(pts[None]).images.copy())[0])


def draw_runs(runs: list[dict], seeds: int, path: Path) -> None:
    """One row per seed, one column per prompt: the final drawing, its IoU with the true shape and pass/fail."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = len(runs) // seeds
    fig, axes = plt.subplots(seeds, cols, figsize=(1.9 * cols, 2.1 * seeds), squeeze=False)
    for ax, run in zip(axes.T.ravel(), runs):  # runs are prompt-major
        image = Drawer(224, run["contour"]).draw(np.asarray(run["positions"])[None]).images[0]
        ax.imshow(image, cmap="gray", vmin=0, vmax=255)
        ok = run["rank"] == 1 and run["iou"] >= (CONVEX_BAR if SHAPES[run["true"]].convex else CONCAVE_BAR)
        ax.set_title(f"{run['prompt']}\nIoU {run['iou']:.2f}, rank {run['rank']}", fontsize=7,
                     color="black" if ok else "tab:red")
        ax.set_axis_off()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
