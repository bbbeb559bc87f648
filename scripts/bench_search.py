"""How many evaluations each search method needs to reach the score of the paper's Algorithm 1.

    python scripts/bench_search.py                        # 9 prompts x 3 seeds, paper and the default method
    python scripts/bench_search.py --prompts "a diamond" --seeds 1

For each prompt and seed (the prompts and contours of `eval_formations.py`,
70 robots, the bundled scorer) it runs the paper's method with Table 1's
settings (n 1600, 50 iterations: 80,000 evaluations) and the other methods
with `--budget` evaluations each, and records every run's best score against
the evaluations spent. The target of a prompt and seed is the paper's final
score there; the table gives, for each method, the evaluations and seconds it
needed to first reach it (the paper's own count is where its best last rose)
and its final score. A run that never reaches it counts as its whole budget
and is marked. The summary line gives the median and worst of the counts
over all runs against the project's goal (median <= 8,000, none above 20,000).
A second line takes as every run's target the paper's median final score over
the prompt's seeds: the seeds of two methods draw unrelated luck, so pairing
them by number measures each run against one draw of the paper's.

Runs are cached in `--cache` (JSON, one entry per method, prompt, seed,
settings and model weights), so the paper's runs (about 80 s each on a 2-core AMX Xeon in bf16)
are paid once; `--fresh` ignores the cache (needed after a change to the search
or the drawing). `--figure` plots best score
against evaluations, one panel per prompt.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import platform
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from rich.console import Console
from rich.table import Table

from eval_formations import PROMPTS
from clipswarm_gcs.formation.params import SearchParams
from clipswarm_gcs.formation.scorers.bundled import WEIGHTS_PATH, load_bundled
from clipswarm_gcs.formation.search import Iteration, search

GOAL_MEDIAN, GOAL_WORST = 8_000, 20_000


def run_key(method: str, prompt: str, seed: int, settings: dict) -> str:
    return json.dumps({"method": method, "prompt": prompt, "seed": seed, **settings}, sort_keys=True)


def run_once(scorer, prompt: str, contour: str, seed: int, method: str, robots: int, budget: int | None) -> dict:
    """One search; its curve is (evaluations, best score so far, seconds) after every iteration."""
    if method == "paper":
        params = SearchParams.scaled(1600, iterations=50, robots=robots, contour=contour, method="paper")
    else:
        params = SearchParams(robots=robots, contour=contour, method=method, budget=budget)
    curve: list[tuple[int, float, float]] = []
    best = -np.inf

    def record(step: Iteration) -> None:
        nonlocal best
        best = max(best, step.best_score)
        curve.append((step.evaluations, best, step.seconds))

    t = time.perf_counter()
    formation = search(prompt, scorer, params, seed=seed, progress=record)
    return {"method": method, "prompt": prompt, "contour": contour, "seed": seed, "score": formation.score,
            "curve": curve, "seconds": time.perf_counter() - t, "positions": formation.positions.tolist()}


def best_at(curve: list, evaluations: int) -> float:
    """A curve's best score once `evaluations` were spent (its last point at or before them)."""
    return max((best for spent, best, _ in curve if spent <= evaluations), default=-np.inf)


def first_reach(curve: list, target: float) -> tuple[int, float, bool]:
    """Evaluations and seconds at which a curve first reaches `target`, and whether it did at all."""
    for evaluations, best, seconds in curve:
        if best >= target - 1e-9:
            return evaluations, seconds, True
    return curve[-1][0], curve[-1][2], False


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--methods", nargs="+", default=["paper", "default"],
                    help="methods to run beside the paper's ('default': the search's default method)")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--robots", type=int, default=70)
    ap.add_argument("--budget", type=int, default=GOAL_WORST, help="evaluations for every method but the paper's")
    ap.add_argument("--prompts", nargs="*", help="only these prompts (default: all nine)")
    ap.add_argument("--precision", default="auto")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--cache", type=Path, default=Path("bench_search.json"))
    ap.add_argument("--also-read", type=Path, nargs="*", default=[],
                    help="more caches to take runs from (read only), e.g. from runs made in parallel")
    ap.add_argument("--fresh", action="store_true", help="run everything again, ignoring the cache")
    ap.add_argument("--figure", type=Path, help="plot best score against evaluations here (PNG)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    methods = list(dict.fromkeys(SearchParams().method if m == "default" else m for m in args.methods))
    scorer = load_bundled(args.precision, "cpu")
    weights = hashlib.sha256(WEIGHTS_PATH.read_bytes()).hexdigest()[:12]  # a retrained model's runs are new runs
    cache = json.loads(args.cache.read_text()) if args.cache.exists() and not args.fresh else {}
    for extra in args.also_read:
        cache = {**json.loads(extra.read_text()), **cache}
    console = Console()
    console.print(f"{platform.processor() or platform.machine()}, {torch.get_num_threads()} threads, "
                  f"bundled scorer in {scorer.precision}", highlight=False)
    prompts = [p for p in PROMPTS if not args.prompts or p[0] in args.prompts]
    runs: dict[tuple[str, str, int], dict] = {}
    for prompt, contour in prompts:
        for seed in range(args.seeds):
            for method in methods:
                settings = {"robots": args.robots, "contour": contour, "precision": scorer.precision, "weights": weights,
                            **({} if method == "paper" else {"budget": args.budget})}
                key = run_key(method, prompt, seed, settings)
                if key not in cache:
                    cache[key] = run_once(scorer, prompt, contour, seed, method, args.robots,
                                          None if method == "paper" else args.budget)
                    args.cache.write_text(json.dumps(cache))
                run = runs[method, prompt, seed] = cache[key]
                console.print(f"{prompt!r} seed {seed} {method}: score {run['score']:+.4f} after "
                              f"{run['curve'][-1][0]} evaluations, {run['seconds']:.0f} s", highlight=False)
    if "paper" not in methods:
        return
    report(console, runs, methods, prompts, args.seeds)
    if args.figure:
        plot(runs, methods, prompts, args.seeds, args.figure)


def report(console: Console, runs: dict, methods: list[str], prompts, seeds: int) -> None:
    """The table and, for each method, the median and worst evaluations to reach the paper's score."""
    others = [m for m in methods if m != "paper"]
    table = Table(title="evaluations (and seconds) to reach the paper's 50-iteration score; the paper's evaluations "
                        f"to reach each method's score at {GOAL_MEDIAN:,}")
    for col in ("prompt", "seed", "paper's score", *[f"{m}: evals (s)" for m in methods],
                *[f"{m}: final" for m in others], *[f"{m} at {GOAL_MEDIAN:,}: score, paper's evals" for m in others]):
        table.add_column(col)
    counts: dict[str, list[int]] = {m: [] for m in methods}
    missed: dict[str, int] = {m: 0 for m in methods}
    factors: dict[str, list[float]] = {m: [] for m in others}
    for prompt, _ in prompts:
        for seed in range(seeds):
            target = runs["paper", prompt, seed]["score"]
            cells = []
            for m in methods:
                evaluations, seconds, reached = first_reach(runs[m, prompt, seed]["curve"], target)
                counts[m].append(evaluations)
                missed[m] += not reached
                cells.append(f"{evaluations:,} ({seconds:.0f})" + ("" if reached else " [red]not reached[/]"))
            finals = [f"{runs[m, prompt, seed]['score']:+.4f}" for m in others]
            equal = []
            for m in others:
                score = best_at(runs[m, prompt, seed]["curve"], GOAL_MEDIAN)
                evaluations, _, reached = first_reach(runs["paper", prompt, seed]["curve"], score)
                factors[m].append(evaluations / GOAL_MEDIAN if reached else np.inf)
                equal.append(f"{score:+.4f}, " + (f"{evaluations:,}" if reached else "never"))
            table.add_row(prompt, str(seed), f"{target:+.4f}", *cells, *finals, *equal)
    console.print(table)
    for m in methods:
        median, worst = statistics.median(counts[m]), max(counts[m])
        met = median <= GOAL_MEDIAN and worst <= GOAL_WORST and not missed[m]
        goal = "" if m == "paper" else " (goal met)" if met else " (goal NOT met)"
        console.print(f"{m}: median {median:,.0f} evaluations, worst {worst:,} over {len(counts[m])} runs, "
                      f"{missed[m]} not reaching it{goal}", highlight=False)
    medians = {p: statistics.median(runs["paper", p, s]["score"] for s in range(seeds)) for p, _ in prompts}
    for m in others:  # the same goal, the target being the paper's median final over a prompt's seeds
        reach = [first_reach(runs[m, p, s]["curve"], medians[p]) for p, _ in prompts for s in range(seeds)]
        spent = [evaluations for evaluations, _, _ in reach]
        console.print(f"{m} against the paper's median score per prompt: median {statistics.median(spent):,.0f} "
                      f"evaluations, worst {max(spent):,}, {sum(not r for _, _, r in reach)} not reaching it",
                      highlight=False)
    for m in others:
        ratio = np.asarray(factors[m])
        share = np.median([best_at(runs[m, p, s]["curve"], GOAL_MEDIAN) / runs["paper", p, s]["score"]
                           for p, _ in prompts for s in range(seeds)])
        times = [f"{x:.1f}x" if np.isfinite(x) else "more than it spends" for x in
                 (np.median(ratio), ratio.min(), ratio.max())]
        console.print(f"the paper needs {times[0]} (median; {times[1]} to {times[2]}) "
                      f"the evaluations to reach {m}'s score at {GOAL_MEDIAN:,} (in {int(np.isinf(ratio).sum())} of "
                      f"{len(ratio)} runs it never does: {m} is above its final score there); {m}'s score at "
                      f"{GOAL_MEDIAN:,} is {share:.3f} of the paper's final one (median)",
                      highlight=False)


def plot(runs: dict, methods: list[str], prompts, seeds: int, path: Path) -> None:
    """Best score against evaluations (log scale), one panel per prompt, one line per method and seed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 3
    rows = -(-len(prompts) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows), squeeze=False)
    colours = dict(zip(methods, ("tab:grey", "tab:blue", "tab:orange", "tab:green")))
    for ax, (prompt, _) in zip(axes.ravel(), prompts):
        for seed in range(seeds):
            for m in methods:
                curve = np.asarray(runs[m, prompt, seed]["curve"])
                ax.step(curve[:, 0], curve[:, 1], where="post", color=colours[m], lw=1.2, alpha=0.8,
                        label=m if seed == 0 else None)
            ax.axhline(runs["paper", prompt, seed]["score"], color="tab:grey", lw=0.6, ls=":")
        ax.axvline(GOAL_MEDIAN, color="tab:red", lw=0.6, ls="--")
        ax.set_xscale("log")
        ax.set_title(prompt, fontsize=9)
        ax.set_xlabel("evaluations", fontsize=8)
        ax.set_ylabel("best score", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=7, loc="lower right")
    for ax in axes.ravel()[len(prompts):]:
        ax.set_axis_off()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
