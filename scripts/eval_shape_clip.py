"""Zero-shot top-1 of the bundled shape CLIP on held-out judged renders (the model card's first number).

    python scripts/eval_shape_clip.py [--n 2048] [--seed 20000]

Renders come from `training_data.FormationData` with a seed the training never
uses, half hull and half alpha contours, robot counts 16-100, with the judge's
hard labels (drawings too close to call between two classes are left out).
Each drawing is classified by the highest cosine among the captions
"a <class>" for every class (32 shapes, a random scatter, an irregular blob).
Prints top-1 over all drawings, over the drawings of shapes (against shape
captions only) and per class.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from rich.console import Console
from rich.table import Table

from clipswarm_gcs.formation.scorers.bundled import load_bundled
from clipswarm_gcs.formation.training_data import CLASSES, SHAPES, FormationData, shape_top1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=2048, help="drawings to generate (those too close to call are dropped)")
    ap.add_argument("--seed", type=int, default=20_000)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    scorer = load_bundled("fp32", "cpu")
    data = FormationData(scorer.image_size, seed=args.seed)
    images, labels = [], []
    for _ in range(args.n // 64):
        s = data.sample(64)
        images.append(s.images[s.labels >= 0])
        labels.append(s.labels[s.labels >= 0])
    x, y = np.concatenate(images), np.concatenate(labels)

    t0 = time.perf_counter()
    img = torch.cat([scorer.encode_images(x[i:i + 256]) for i in range(0, len(x), 256)])
    seconds = time.perf_counter() - t0
    txt = scorer.encode_texts([f"a {c}" for c in CLASSES])
    pred = (img @ txt.T).argmax(1).numpy()

    console = Console()
    table = Table(title="per class (all-class top-1)")
    for col in ("class", "drawings", "top-1", "most confused with"):
        table.add_column(col)
    for k, name in enumerate(CLASSES):
        sel = y == k
        if not sel.any():
            table.add_row(name, "0", "-", "(the judge keeps no drawing of it)")
            continue
        wrong = pred[sel][pred[sel] != k]
        confused = CLASSES[np.bincount(wrong).argmax()] if len(wrong) else ""
        table.add_row(name, str(int(sel.sum())), f"{(pred[sel] == k).mean():.3f}", confused)
    console.print(table)
    console.print(f"drawings: {len(y)} ({(y < len(SHAPES)).sum()} of shapes); "
                  f"image encoding {len(y) / seconds:.0f} images/s")
    console.print(f"zero-shot top-1, all {len(CLASSES)} classes: [bold]{(pred == y).mean():.3f}[/]")
    console.print(f"zero-shot top-1, shape drawings vs the {len(SHAPES)} shape captions: "
                  f"[bold]{shape_top1(img.numpy(), txt[: len(SHAPES)].numpy(), y):.3f}[/]")


if __name__ == "__main__":
    main()
