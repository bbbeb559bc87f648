"""Does the default search draw everyday things it was never shown this way? Held-out and everyday prompts.

    python scripts/eval_vocabulary.py                          # held-out drawings and 50 everyday prompts, m 50 and 70
    python scripts/eval_vocabulary.py --set held-out --robots 70 --limit 40 --json out.json --figure fig.png
    python scripts/eval_vocabulary.py --shard 0/2 --json a.json & python scripts/eval_vocabulary.py --shard 1/2 --json b.json
    python scripts/eval_vocabulary.py --merge a.json b.json --figure docs/vocabulary.png   # the table of both

Two sets of cases, each a prompt and the silhouette it should give:
- held-out: Font Awesome's drawings of names Material Design also has (`shape_library`): the
  model was trained on the Material drawing only, so this asks whether the search finds *a cat*,
  not the cat it learned;
- everyday: 50 prompts of animals, vehicles, tools, weather, symbols, letters and digits, judged
  against the silhouette of the class they name.

Each case runs `find_formations`, the commands' own search (the default race, 8,000 evaluations,
the drawing chosen per prompt, the layout polish), at each robot count. Its found outline is
centred and scaled to area 1 (`judge.normalized_contour_mask`, 160 px) and compared by IoU
with the case's silhouette and with 20 other silhouettes of the same set (drawn by seed):
recognised when its own is the highest. Prints a line per search and a summary table
(recognition top-1, median IoU, time per prompt) and, beside the recognition, that of the
drawing the model was trained on for the same name, itself (held out: Material Design's cat against
Font Awesome's cat and 20 other Font Awesome drawings), which no search can be expected to beat by
much. `--figure` draws 24 found formations beside their silhouettes.
"""

from __future__ import annotations

import argparse
import io
import json
import time
from pathlib import Path

import numpy as np
import torch
from rich.console import Console

import shape_library
from clipswarm_gcs.formation.find import find_formations
from clipswarm_gcs.formation.shapes import polygon_mask
from clipswarm_gcs.formation.judge import JUDGE_EXTENT, JUDGE_RES, normalized_contour_mask

EVERYDAY = (
    # animals
    "a cat", "a kitty", "a dog", "a fish", "a rabbit", "a bird", "a horse", "an elephant", "a penguin", "a shark",
    "a duck", "a cow", "a spider", "a frog", "a dove",
    # vehicles
    "an airplane", "a plane", "a car", "a bus", "a truck", "a rocket", "a train", "a helicopter",
    # tools and things
    "a hammer", "a wrench", "a key", "a scissors", "a guitar", "a bell", "a cup", "a tree", "a house",
    # weather
    "a cloud", "an umbrella", "a snowflake", "a lightning bolt", "a moon",
    # symbols
    "a heart", "a star", "an anchor", "a crown", "a flag", "a music note", "a skull",
    # letters and digits
    "the letter A", "the letter K", "the letter S", "the number 2", "the number 7", "the number 5",
)
DISTRACTORS = 20


def cases(which: str, lib: shape_library.Library, seed: int) -> list[dict]:
    """(prompt, silhouette, 20 other silhouettes of the same set) for one set."""
    rng = np.random.default_rng(seed)
    by_phrase = {p: c for c in lib.classes for p in c.phrases}
    if which == "held-out":  # the drawing of the class its name reaches, if any (a name shared is no class's)
        pool = [(f"a {name}", poly, getattr(by_phrase.get(name), "polygons", [None])[0])
                for name, poly in lib.held_out]
    else:
        pool = []
        for prompt in EVERYDAY:
            words = prompt.split(" ", 1)[1].lower()
            c = by_phrase.get(words)
            if c is None:
                print(f"  no class answers {prompt!r}: left out")
                continue
            pool.append((prompt, c.polygons[0], c.polygons[0]))
        others = [c.polygons[0] for c in lib.classes]
    out = []
    for i, (prompt, poly, drawing) in enumerate(pool):
        if which == "held-out":
            picks = rng.choice([j for j in range(len(pool)) if j != i], DISTRACTORS, replace=False)
            rivals = [pool[j][1] for j in picks]
        else:
            rivals = [others[j] for j in rng.choice(len(others), DISTRACTORS, replace=False)]
        out.append({"set": which, "prompt": prompt, "silhouette": poly, "rivals": rivals, "trained": drawing})
    return out


def masks(polys: list[np.ndarray]) -> np.ndarray:
    return np.stack([polygon_mask(p, JUDGE_RES, JUDGE_EXTENT).ravel() for p in polys]).astype(np.float32)


def judge(positions: np.ndarray, contour: str, case: dict) -> tuple[float, bool, float]:
    """(IoU with its silhouette, recognised, best rival's IoU)."""
    return judge_mask(normalized_contour_mask(positions, contour).ravel().astype(np.float32), case)


def ceiling(case: dict) -> bool:
    """Whether the drawing the model was trained on for the prompt's name, itself and not drawn by robots,
    is recognised against the case's silhouette and rivals: the best any search can expect from drawing it."""
    return case["trained"] is not None and judge_mask(masks([case["trained"]])[0], case)[1]


def judge_mask(found: np.ndarray, case: dict) -> tuple[float, bool, float]:
    ref = masks([case["silhouette"], *case["rivals"]])
    inter = ref @ found
    ious = inter / np.maximum(ref.sum(1) + found.sum() - inter, 1)
    return float(ious[0]), bool(ious[0] > ious[1:].max()), float(ious[1:].max())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--set", choices=["held-out", "everyday", "both"], default="both")
    ap.add_argument("--robots", type=int, nargs="+", default=[50, 70])
    ap.add_argument("--budget", type=int, help="evaluations per search (default: the method's own)")
    ap.add_argument("--limit", type=int, help="only the first N cases of each set")
    ap.add_argument("--shard", default="0/1", help="K/N: only every Nth case from the Kth (parallel runs)")
    ap.add_argument("--seed", type=int, default=0, help="the search's seed and the distractors' draw")
    ap.add_argument("--merge", type=Path, nargs="+", help="no search: the table (and figure) of these runs' JSON")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--figure", type=Path)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    runs = ([r for path in args.merge for r in json.loads(path.read_text())["runs"]] if args.merge
            else run_cases(args))
    print("\n| set | robots | cases | recognised (top-1 of 21) | the trained drawing itself | median IoU | "
          "median s / prompt |")
    print("|---|---|---|---|---|---|---|")
    for which in dict.fromkeys(r["set"] for r in runs):
        for robots in sorted({r["robots"] for r in runs}):
            rs = [r for r in runs if r["set"] == which and r["robots"] == robots]
            if not rs:
                continue
            top = np.mean([r.get("ceiling", np.nan) for r in rs])
            print(f"| {which} | {robots} | {len(rs)} | {np.mean([r['recognised'] for r in rs]):.1%} | {top:.1%} | "
                  f"{np.median([r['iou'] for r in rs]):.3f} | {np.median([r['seconds'] for r in rs]):.1f} |")
    if args.json:
        args.json.write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "runs": runs}))
    if args.figure:
        draw(runs, args.figure)


def run_cases(args: argparse.Namespace) -> list[dict]:
    """Every case of the sets asked for (this shard's), searched at every robot count; a line each."""
    lib = shape_library.load()
    todo = []
    for which in (["held-out", "everyday"] if args.set == "both" else [args.set]):
        todo += cases(which, lib, args.seed)[:args.limit]
    k, n = map(int, args.shard.split("/"))
    quiet = Console(file=io.StringIO())
    runs = []
    for case in todo[k::n]:
        for robots in args.robots:
            t = time.perf_counter()
            [f] = find_formations([case["prompt"]], quiet, precision="fp32", device="cpu", seed=args.seed,
                                  robots=robots, budget=args.budget)
            dt = time.perf_counter() - t
            contour = f.params["contour"]
            iou, ok, rival = judge(f.positions, contour, case)
            runs.append({"set": case["set"], "prompt": case["prompt"], "robots": robots, "contour": contour,
                         "iou": iou, "recognised": ok, "best_rival_iou": rival, "ceiling": ceiling(case),
                         "score": f.score, "seconds": dt,
                         "positions": f.positions.tolist(), "silhouette": case["silhouette"].tolist()})
            print(f"{case['set']:8s} {case['prompt']!r:24s} m {robots}: IoU {iou:.3f} (rival {rival:.3f}) "
                  f"{'yes' if ok else 'NO '} {contour} {dt:.0f} s", flush=True)
    return runs


def draw(runs: list[dict], path: Path, count: int = 24) -> None:
    """`count` found formations (the largest robot count), each beside the silhouette it should be."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from clipswarm_gcs.formation.render import Drawer

    top = max(r["robots"] for r in runs)
    pick = [r for r in runs if r["robots"] == top]
    pick = [pick[i] for i in np.linspace(0, len(pick) - 1, min(count, len(pick))).round().astype(int)]
    cols = 6
    rows = -(-len(pick) // cols)
    fig, axes = plt.subplots(rows, 2 * cols, figsize=(2 * cols * 1.1, rows * 1.35), squeeze=False)
    for ax in axes.ravel():
        ax.set_axis_off()
    for k, r in enumerate(pick):
        a, b = axes[k // cols, 2 * (k % cols)], axes[k // cols, 2 * (k % cols) + 1]
        a.imshow(~polygon_mask(np.asarray(r["silhouette"]), 96, JUDGE_EXTENT), cmap="gray", vmin=0, vmax=1)
        image = Drawer(96, r["contour"]).draw(np.asarray(r["positions"])[None]).images[0]
        b.imshow(image, cmap="gray", vmin=0, vmax=255)
        b.set_title(f"IoU {r['iou']:.2f}", fontsize=6, color="black" if r["recognised"] else "tab:red")
        a.set_title(r["prompt"][:18], fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


if __name__ == "__main__":
    main()
