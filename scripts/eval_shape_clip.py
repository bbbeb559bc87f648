"""Zero-shot top-1 of the bundled shape CLIP on judged drawings it never saw (the model card's first numbers).

    python scripts/eval_shape_clip.py [--n 2048] [--seed 20000]

Drawings come from `vocabulary_data.VocabularyData` with a seed training never
uses (every class of the library, hull or alpha, contour or lights, 16-100
robots). A drawing counts where the judge gives one class at least half its
target (morphs and near-twins that are honestly two shapes are left out). Each
is classified by the highest cosine among the captions "a <name>" of every
shape. Prints top-1 over all shapes, top-1 of the geometric shapes' drawings
among the geometric shapes' captions, and top-5.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

import shape_library
from clipswarm_gcs.formation.scorers.bundled import load_bundled
from vocabulary_data import VocabularyData


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=2048, help="drawings to generate (unclear ones are dropped)")
    ap.add_argument("--seed", type=int, default=20_000)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    scorer = load_bundled("fp32", "cpu")
    lib = shape_library.load()
    data = VocabularyData(lib, scorer.image_size, seed=args.seed)
    images, labels = [], []
    for _ in range(args.n // 64):
        c = data.sample(64)
        clear = (c.targets[:, :data.k].max(1) >= 0.5) & (c.meant < data.k)
        images.append(c.images[clear])
        labels.append(c.targets[clear, :data.k].argmax(1))
    x, y = np.concatenate(images), np.concatenate(labels)
    t0 = time.perf_counter()
    img = torch.cat([scorer.encode_images(x[i:i + 256]) for i in range(0, len(x), 256)])
    seconds = time.perf_counter() - t0
    sims = img @ scorer.encode_texts([f"a {n}" for n in scorer.vocabulary.names]).T
    top5 = sims.topk(5, dim=1).indices.numpy()
    geometric = np.array(["geometric" in c.sources for c in lib.classes])
    g = geometric[y]
    sub = sims[torch.from_numpy(g)][:, torch.from_numpy(geometric)]
    g_pred = np.nonzero(geometric)[0][sub.argmax(1).numpy()]
    print(f"{len(y)} clear drawings of {len(np.unique(y))} shapes ({g.sum()} of the geometric ones); "
          f"image encoding {len(y) / seconds:.0f} images/s")
    print(f"top-1 over all {data.k} shapes: {(top5[:, 0] == y).mean():.3f}; top-5: {(top5 == y[:, None]).any(1).mean():.3f}")
    print(f"geometric drawings, top-1 over the {geometric.sum()} geometric shapes: {(g_pred == y[g]).mean():.3f}")


if __name__ == "__main__":
    main()
