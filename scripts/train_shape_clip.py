"""Train the bundled shape CLIP from generated formation drawings only, and write it into the package.

    python scripts/train_shape_clip.py --seed 0        # the shipped checkpoint: stages 500 + 300 steps

Each stage trains on judged drawings from `training_data.FormationData`
(stage 2 with more concave shapes, `STAGE_DATA`). Each step's loss is CLIP's
symmetric contrastive loss with every same-class pair counted as a positive,
a cross-entropy of each image against one caption per class (the rival set
the scorer's margin uses) and both towers against per-class anchors.

`--rounds` hardens the model against the search: it runs short searches with
the current model, lets the contour-IoU judge label their winners (near misses
become blobs), and keeps training on fresh drawings plus all winners mined so far.

The checkpoint is written into clipswarm_gcs/models/ every `--save-every`
steps and at the end; a run is deterministic for a seed up to CPU thread scheduling.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import save_file

from clipswarm_gcs.formation.scorers.bundled import CONFIG_PATH, WEIGHTS_PATH, WordTokenizer, build_model
from clipswarm_gcs.formation.training_data import (BLOB, CLASSES, SHAPES, FormationData, caption,
                                                   MIN_IOU, caption_vocabulary, contour_ious)

IMAGE_SIZE = 96
MEAN = (1.0, 1.0, 1.0)  # white paper -> 0: patches without ink embed to nothing but their position
STD = (0.5, 0.5, 0.5)


def model_config(vocab_size: int) -> dict:
    """open_clip CLIP kwargs: a 96 px ViT with 12 px patches and a two-layer word-level text tower."""
    return {
        "embed_dim": 128,
        "vision_cfg": {"image_size": IMAGE_SIZE, "patch_size": 12, "width": 128, "layers": 3, "head_width": 32,
                       "mlp_ratio": 4.0},
        "text_cfg": {"context_length": 16, "vocab_size": vocab_size, "width": 128, "heads": 4, "layers": 2},
    }


STAGE_DATA = ({}, {"concave_weight": 4.0, "alpha_min_robots": 36})
"""FormationData settings per stage: stage 2 draws concave shapes, which stage 1 saw too rarely, more often."""


class Stream(torch.utils.data.IterableDataset):
    """Judged drawings, one chunk (one robot count, one contour kind) at a time, in a worker process."""

    def __init__(self, seed: int, chunk: int, settings: dict) -> None:
        self.seed, self.chunk, self.settings = seed, chunk, settings

    def __iter__(self):
        data = FormationData(IMAGE_SIZE, seed=self.seed, **self.settings)
        while True:
            s = data.sample(self.chunk)
            yield torch.from_numpy(s.images), torch.from_numpy(s.labels)


def to_input(images: torch.Tensor) -> torch.Tensor:
    """uint8 (n, s, s) -> normalised (n, 3, s, s) float, as `ClipScorer.prepare` does."""
    mean = torch.tensor(MEAN).view(1, 3, 1, 1)
    std = torch.tensor(STD).view(1, 3, 1, 1)
    return (images.unsqueeze(1).float() / 255.0 - mean) / std


ANCHOR_SCALE = 20.0


def loss_fn(model, anchors: torch.Tensor, tok: WordTokenizer, images: torch.Tensor, labels: torch.Tensor,
            rng: np.random.Generator) -> torch.Tensor:
    """CLIP's loss with same-class positives + image-vs-class-captions CE + both towers vs class anchors.

    The anchors (one learned unit vector per class, used only in training) pull
    both towers' embeddings apart by class from the first step; without them a
    from-scratch CLIP's embeddings start nearly identical and the contrastive
    terms alone move them very slowly on this compute budget.
    """
    texts = [caption(CLASSES[int(y)], rng) for y in labels]
    protos = [caption(c, rng, fillers=0.0) for c in CLASSES]
    img = F.normalize(model.encode_image(to_input(images)), dim=-1)
    txt = F.normalize(model.encode_text(tok(texts + protos)), dim=-1)
    scale = model.logit_scale.exp().clamp(max=100)
    logits = scale * img @ txt[: len(texts)].T
    same = (labels[:, None] == labels[None, :]).float()
    target = same / same.sum(1, keepdim=True)
    clip = (-(target * logits.log_softmax(1)).sum(1).mean() - (target * logits.T.log_softmax(1)).sum(1).mean()) / 2
    classes = F.cross_entropy(scale * img @ txt[len(texts):].T, labels)
    a = F.normalize(anchors, dim=-1)
    anchor = (F.cross_entropy(ANCHOR_SCALE * img @ a.T, labels)
              + F.cross_entropy(ANCHOR_SCALE * txt @ a.T, torch.cat([labels, torch.arange(len(CLASSES))])))
    return clip + classes + anchor


@torch.no_grad()
def zero_shot(model, tok: WordTokenizer, images: torch.Tensor, labels: torch.Tensor) -> float:
    """Top-1 over every class with the captions "a <class>"."""
    model.eval()
    txt = F.normalize(model.encode_text(tok([f"a {c}" for c in CLASSES])), dim=-1)
    pred = torch.cat([(F.normalize(model.encode_image(to_input(images[i:i + 256])), dim=-1) @ txt.T).argmax(1)
                      for i in range(0, len(images), 256)])
    model.train()
    return float((pred == labels).float().mean())


def save(model, config: dict, step: int, extra: dict) -> None:
    state = {k: v.detach().contiguous().clone() for k, v in model.state_dict().items()}
    WEIGHTS_PATH.parent.mkdir(parents=True, exist_ok=True)
    tmp = WEIGHTS_PATH.with_suffix(".tmp")
    save_file(state, str(tmp), metadata={"step": str(step)})
    tmp.chmod(0o644)
    tmp.replace(WEIGHTS_PATH)
    tmp = CONFIG_PATH.with_suffix(".tmp")
    tmp.write_text(json.dumps({**config, "train": {**config.get("train", {}), **extra, "step": step}}, indent=1))
    tmp.replace(CONFIG_PATH)  # readers (a search started meanwhile) never see half a file


def mine(model, config: dict, rng: np.random.Generator, args) -> tuple[np.ndarray, np.ndarray]:
    """Short searches with the current model; their winners labelled by the contour-IoU judge."""
    from clipswarm_gcs.formation.render import Drawer
    from clipswarm_gcs.formation.scorers.bundled import scorer_from
    from clipswarm_gcs.formation.search import SearchParams, search

    scorer = scorer_from(model, config, precision="fp32")
    images, labels = [], []
    names = list(SHAPES)
    for name in args.mine_shapes:
        i = names.index(name)
        contour = "hull" if SHAPES[name].convex and rng.random() < 0.6 else "alpha"
        params = SearchParams(robots=int(rng.choice([20, 40, 70, 70])), iterations=args.mine_iterations,
                              population=400, best=10, sampled=60, interior=5, random=60, contour=contour)
        found = []
        search(caption(name, rng, fillers=0.0), scorer, params, seed=int(rng.integers(1 << 30)),
               progress=lambda it: found.append(it.best_positions))
        forms = np.stack(found[1::2])  # B every other iteration: several distinct winners per search
        ious = contour_ious(forms, contour)
        own, best = ious[:, i], ious.argmax(1)
        # a winner is the prompt's shape only when clearly so; a good other shape is that shape; the rest,
        # near misses included (what the search exploits), are blobs
        lab = np.where(best == i, np.where(own >= MIN_IOU[i] + 0.03, i, CLASSES.index(BLOB)),
                       np.where(ious.max(1) >= MIN_IOU[best] + 0.03, best, CLASSES.index(BLOB)))
        images.append(Drawer(IMAGE_SIZE, contour).draw(forms).images.copy())
        labels.append(lab)
        print(f"  mined {name:18s} {contour:5s} own IoU {own.max():.2f} -> {[CLASSES[j][:6] for j in lab]}",
              flush=True)
    model.train().requires_grad_(True)
    return np.concatenate(images), np.concatenate(labels)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, nargs="+", default=[500, 300],
                    help="optimiser steps of each stage (each stage: warm-up, cosine decay, fresh optimiser)")
    ap.add_argument("--lrs", type=float, nargs="+", default=[1e-3, 5e-4], help="peak learning rate of each stage")
    ap.add_argument("--from-stage", type=int, default=1,
                    help="start at this stage (1-based) from the checkpoint in the package")
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--rounds", type=int, default=0, help="search-hardening rounds after the stages")
    ap.add_argument("--round-steps", type=int, default=150)
    ap.add_argument("--mine-shapes", nargs="+", default=["drop", "diamond", "circle", "kite", "house", "square",
                                                         "triangle", "inverted triangle", "hexagon", "star"],
                    help="shapes searched for in each round (default: the paper's nine and a star)")
    ap.add_argument("--mine-iterations", type=int, default=8)
    ap.add_argument("--save-every", type=int, default=50)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    if len(args.steps) != len(args.lrs):
        ap.error("give one --lrs value per --steps value")

    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    vocab = caption_vocabulary()
    tok = WordTokenizer(vocab, 16)
    config = {"name": "shape-clip", "version": 1, "model_cfg": model_config(tok.vocab_size), "vocab": vocab,
              "image_norm": {"size": IMAGE_SIZE, "mean": MEAN, "std": STD}, "classes": list(CLASSES),
              "train": {"seed": args.seed, "batch": args.batch, "steps": args.steps, "lrs": args.lrs}}
    model = build_model(config["model_cfg"])
    if args.from_stage > 1:
        from safetensors.torch import load_file
        model.load_state_dict(load_file(str(WEIGHTS_PATH)))
    print(f"{sum(p.numel() for p in model.parameters()) / 1e6:.2f} M parameters, vocabulary {tok.vocab_size}")

    held_data = FormationData(IMAGE_SIZE, seed=10_000 + args.seed)
    held = [held_data.sample(64) for _ in range(12)]
    held_x = torch.from_numpy(np.concatenate([h.images for h in held]))
    held_y = torch.from_numpy(np.concatenate([h.labels for h in held]))
    t0 = time.time()

    def run(stage: int, steps: int, lr: float, tag: str,
            extra_data: tuple[np.ndarray, np.ndarray] | None = None) -> np.random.Generator:
        """One stage; everything random restarts from the seed, so a stage resumed from disk is the same stage."""
        if stage > 1:
            torch.manual_seed(args.seed)
        rng = np.random.default_rng(args.seed)
        settings = STAGE_DATA[min(stage, len(STAGE_DATA)) - 1]
        loader = iter(torch.utils.data.DataLoader(Stream(args.seed, args.batch // 2, settings), batch_size=None,
                                                  num_workers=1, prefetch_factor=4))
        if stage == 1:
            start = torch.randn(len(CLASSES), config["model_cfg"]["embed_dim"]) * 0.1
        else:  # later stages start their anchors at the classes' own caption embeddings
            with torch.no_grad():
                start = model.encode_text(tok([f"a {c}" for c in CLASSES]))
        anchors = torch.nn.Parameter(start.clone())
        decay = [p for n, p in model.named_parameters() if p.ndim >= 2 and "embedding" not in n]
        other = [p for n, p in model.named_parameters() if not (p.ndim >= 2 and "embedding" not in n)]
        opt = torch.optim.AdamW([{"params": decay, "weight_decay": 0.05},
                                 {"params": other + [anchors], "weight_decay": 0.0}], lr=lr, betas=(0.9, 0.98))
        warm = min(100, steps // 10)
        for step in range(1, steps + 1):
            for g in opt.param_groups:
                g["lr"] = lr * min(1.0, step / max(warm, 1)) * 0.5 * (1 + math.cos(math.pi * step / steps))
            a, b = next(loader), next(loader)
            x, y = torch.cat([a[0], b[0]]), torch.cat([a[1], b[1]])
            if extra_data is not None and len(extra_data[1]):
                pick = rng.integers(len(extra_data[1]), size=args.batch // 4)
                x = torch.cat([x, torch.from_numpy(extra_data[0][pick])])
                y = torch.cat([y, torch.from_numpy(extra_data[1][pick])])
            loss = loss_fn(model, anchors, tok, x, y, rng)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
            opt.step()
            if step % 25 == 0:
                print(f"{tag} step {step}/{steps} loss {loss.item():.3f} {time.time() - t0:.0f}s", flush=True)
            if step % args.save_every == 0 or step == steps:
                acc = zero_shot(model, tok, held_x, held_y)
                print(f"{tag} step {step}: held-out zero-shot top-1 {acc:.3f}", flush=True)
                save(model, config, step, {"stage": tag, "held_out_top1": acc, "minutes": (time.time() - t0) / 60})
        return rng

    rng = np.random.default_rng(args.seed)
    for stage, (steps, lr) in enumerate(zip(args.steps, args.lrs), start=1):
        if stage >= args.from_stage:
            rng = run(stage, steps, lr, f"stage{stage}")
    mined_x = np.zeros((0, IMAGE_SIZE, IMAGE_SIZE), np.uint8)
    mined_y = np.zeros(0, np.int64)
    for r in range(1, args.rounds + 1):
        x, y = mine(model, config, rng, args)
        mined_x, mined_y = np.concatenate([mined_x, x]), np.concatenate([mined_y, y])
        run(len(args.steps) + r, args.round_steps, args.lrs[-1] * 0.5, f"round{r}", (mined_x, mined_y))
    print(f"done in {(time.time() - t0) / 60:.1f} min; wrote {WEIGHTS_PATH} and {CONFIG_PATH}")


if __name__ == "__main__":
    main()
