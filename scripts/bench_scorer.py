"""Search-loop throughput against the raw image encoder, in one run.

For an open_clip model with random weights (no download), or the bundled model
(`--model bundled`), per precision:
  raw  - `encode_image` on ready, normalised tensors, batch after batch;
  loop - the whole search (`search()`: draw, normalise, encode, select, breed),
         evaluations per second over its iterations.
The raw timing is taken before and after the loop and averaged, so a change
in machine load hits both alike. The ratio loop/raw says how much of the
encoder's speed the search keeps (target >= 0.9). On a machine shared with
other jobs that ratio follows the load, so the table also gives the drawing
alone (`Drawer.draw`, ms per formation, on one thread beside nothing) next to
the encoder's ms per image: the figure that does not depend on the load.
The last column is what one score gradient costs (`slope.Slope`, which a race
with a differentiable scorer takes every iteration), in ms and in encoder
images: the search counts it as `slope.GRADIENT_COST` evaluations.
Prints a markdown table.

    .venv/bin/python scripts/bench_scorer.py                   # ViT-B-32, fp32 and bf16, hull and alpha
    .venv/bin/python scripts/bench_scorer.py --precisions bf16 --contours hull
    .venv/bin/python scripts/bench_scorer.py --model bundled --precisions fp32 --population 1024  # the offline default
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
import open_clip
import torch

from clipswarm_gcs.formation.params import SearchParams
from clipswarm_gcs.formation.render import Drawer
from clipswarm_gcs.formation.scorers.bundled import load_bundled
from clipswarm_gcs.formation.scorers.openclip import ClipScorer, ImageNorm, resolve_device
from clipswarm_gcs.formation.search import Iteration, search
from clipswarm_gcs.formation.slope import Slope


def raw_encoder(scorer: ClipScorer, images: int, batch_size: int) -> float:
    """Images per second of the encoder alone on one prepared batch, encoded over and over."""
    rng = np.random.default_rng(0)
    batch = scorer.prepare(Drawer(scorer.image_size).draw(rng.uniform(0, 100, (batch_size, 70, 2))).images)
    scorer.encode_prepared(batch)  # warm-up
    rounds = max(1, images // batch_size)
    start = time.perf_counter()
    for _ in range(rounds):
        scorer.encode_prepared(batch)
    return rounds * batch_size / (time.perf_counter() - start)


def drawing(size: int, contour: str, batch_size: int, rounds: int = 5) -> float:
    """Milliseconds per formation of `Drawer.draw` alone (70 random robots), the fastest of a few batches."""
    formations = np.random.default_rng(1).uniform(0, 100, (batch_size, 70, 2))
    drawer = Drawer(size, contour)
    drawer.draw(formations)  # warm-up
    best = np.inf
    for _ in range(rounds):
        start = time.perf_counter()
        drawer.draw(formations)
        best = min(best, time.perf_counter() - start)
    return best / batch_size * 1e3


def gradient(scorer: ClipScorer, contour: str, formations: int = 16) -> float:
    """Milliseconds per formation of a score gradient (`slope.Slope`: the scorer forward and back, and the pull-back
    through the drawing's soft twin), 70 random robots."""
    scorer.set_prompt("a diamond")
    slope = Slope(scorer, contour, "contour")
    slope.limit = 10**9
    batch = np.random.default_rng(2).uniform(0, 100, (formations, 70, 2))
    best = np.inf
    for _ in range(3):  # the first is a warm-up
        start = time.perf_counter()
        slope(batch)
        best = min(best, time.perf_counter() - start)
    return best / formations * 1e3


def search_loop(scorer: ClipScorer, params: SearchParams) -> float:
    """Evaluations per second of the whole search, first drawing to last score."""
    last: list[Iteration] = []
    search("a diamond", scorer, params, seed=0, progress=last.append)
    return last[-1].evals_per_second


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="ViT-B-32", help="an open_clip model name (random weights) or bundled")
    ap.add_argument("--precisions", nargs="+", default=["fp32", "bf16"])
    ap.add_argument("--contours", nargs="+", default=["hull", "alpha"])
    ap.add_argument("--device", default=None)
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--raw-images", type=int, default=128, help="images the raw encoder timing covers")
    ap.add_argument("--population", type=int, default=128,
                    help="n, a multiple of the batch size; b, k, r scale with it from Table 1 (128: b 3, k 20, r 24)")
    ap.add_argument("--iterations", type=int, default=2)
    args = ap.parse_args()

    device = resolve_device(args.device)
    q = args.population / 1600  # Table 1 scaled: n = b + 22b (alter) + 5b (interior) + k + r
    best, sampled = max(1, round(40 * q)), round(250 * q)
    base = SearchParams(population=args.population, best=best, sampled=sampled,
                        random=max(0, args.population - 28 * best - sampled), iterations=args.iterations,
                        batch_size=args.batch_size, method="paper")
    torch.manual_seed(0)
    bundled = args.model == "bundled"
    if not bundled:
        model = open_clip.create_model(args.model, pretrained=None)
        tokenizer = open_clip.get_tokenizer(args.model)
    print(f"{args.model} {'as shipped' if bundled else 'random weights'} on {device} ({platform.machine()} "
          f"{torch.backends.cpu.get_cpu_capability()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads); "
          f"batch {args.batch_size}, loop: n={base.population} m={base.robots} x {base.iterations} iterations\n")
    print("| model | precision | contour | raw encoder, img/s (before, after) | search loop, evals/s | loop / raw "
          "| encoder, ms/image | drawing, ms/formation | gradient, ms/formation (/ encoder) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for precision in args.precisions:
        scorer = (load_bundled(precision, str(device)) if bundled else
                  ClipScorer(model, tokenizer, ImageNorm.from_model(model), device=device, precision=precision,
                             id=f"{args.model}:random"))
        for contour in args.contours:
            before = raw_encoder(scorer, args.raw_images // 2, args.batch_size)
            loop = search_loop(scorer, SearchParams(**{**base.__dict__, "contour": contour}))
            after = raw_encoder(scorer, args.raw_images // 2, args.batch_size)
            raw = (before + after) / 2  # around the loop, so a change in machine load hits both alike
            draw = drawing(scorer.image_size, contour, args.batch_size)
            slope = gradient(scorer, contour)
            print(f"| {args.model} | {precision} | {contour} | {raw:.1f} ({before:.1f}, {after:.1f}) | {loop:.1f} "
                  f"| {loop / raw:.2f} | {1e3 / raw:.1f} | {draw:.2f} | {slope:.1f} ({slope * raw / 1e3:.1f}) |",
                  flush=True)


if __name__ == "__main__":
    main()
