"""Train the bundled shape CLIP from generated formation drawings only, and write it into the package.

    python scripts/train_shape_clip.py --seed 0        # the shipped checkpoint

Every step trains on fresh judged drawings from `training_data.FormationData`
(shapes, morphs between shapes, scatters and blobs in the search's own style),
each with the judge's soft target over the classes. The loss is the soft
cross-entropy of each image against one caption per class (the rival set the
scorer's margin uses, worded afresh every step from the templates and
synonyms), plus both towers against learned per-class anchors.

`--rounds` hardens the model against the search: it runs short searches with
the current model, lets the contour-IoU judge label their winners, and keeps
training on fresh drawings plus all winners mined so far.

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
from clipswarm_gcs.formation.training_data import (CLASSES, SHAPES, FormationData, caption, caption_vocabulary,
                                                   contour_ious, shape_top1, soft_targets)

IMAGE_SIZE = 96
MEAN = (1.0, 1.0, 1.0)  # white paper -> 0: patches without ink embed to nothing but their position
STD = (0.5, 0.5, 0.5)


def model_config(vocab_size: int) -> dict:
    """open_clip CLIP kwargs: a small ModifiedResNet (CLIP's RN50 family) at 96 px and a word-level text tower.

    A convolutional tower, not a ViT: on these line drawings a ResNet of width
    16 reached 0.94 held-out top-1 in 250 steps where a ViT of the same speed
    (96 px, 12 px patches, width 128, 3 layers) reached 0.48.
    """
    return {
        "embed_dim": 128,
        "vision_cfg": {"image_size": IMAGE_SIZE, "layers": [1, 1, 1, 1], "width": 16, "head_width": 32},
        "text_cfg": {"context_length": 16, "vocab_size": vocab_size, "width": 128, "heads": 4, "layers": 2},
    }


class Stream(torch.utils.data.IterableDataset):
    """Judged drawings, one chunk (one robot count, one contour kind) at a time, in a worker process."""

    def __init__(self, seed: int, chunk: int) -> None:
        self.seed, self.chunk = seed, chunk

    def __iter__(self):
        data = FormationData(IMAGE_SIZE, seed=self.seed)
        while True:
            s = data.sample(self.chunk)
            yield torch.from_numpy(s.images), torch.from_numpy(s.targets)


def to_input(images: torch.Tensor) -> torch.Tensor:
    """uint8 (n, s, s) -> normalised (n, 3, s, s) float, as `ClipScorer.prepare` does."""
    mean = torch.tensor(MEAN).view(1, 3, 1, 1)
    std = torch.tensor(STD).view(1, 3, 1, 1)
    return (images.unsqueeze(1).float() / 255.0 - mean) / std


ANCHOR_SCALE = 20.0


def soft_cross_entropy(logits: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    return -(targets * logits.log_softmax(1)).sum(1).mean()


def loss_fn(model, anchors: torch.Tensor, tok: WordTokenizer, images: torch.Tensor, targets: torch.Tensor,
            rng: np.random.Generator, caption_sets: int = 2) -> torch.Tensor:
    """Images against every class's caption (soft targets) + both towers against per-class anchors.

    Each step words every class afresh `caption_sets` times (templates,
    synonyms, filler words), so all paraphrases of a class learn one embedding.
    The anchors (one learned unit vector per class, used only in training)
    pull both towers apart by class from the first step; without them a
    from-scratch CLIP's embeddings start nearly identical and the contrastive
    terms alone move them very slowly on this compute budget.
    """
    k = len(CLASSES)
    texts = [caption(c, rng, fillers=0.15 if j else 0.0) for j in range(caption_sets) for c in CLASSES]
    img = F.normalize(model.encode_image(to_input(images)), dim=-1)
    txt = F.normalize(model.encode_text(tok(texts)), dim=-1)
    scale = model.logit_scale.exp().clamp(max=100)
    classes = sum(soft_cross_entropy(scale * img @ txt[j * k:(j + 1) * k].T, targets)
                  for j in range(caption_sets)) / caption_sets
    a = F.normalize(anchors, dim=-1)
    anchor = (soft_cross_entropy(ANCHOR_SCALE * img @ a.T, targets)
              + F.cross_entropy(ANCHOR_SCALE * txt @ a.T, torch.arange(k).repeat(caption_sets)))
    return classes + anchor


@torch.no_grad()
def zero_shot(model, tok: WordTokenizer, images: torch.Tensor, labels: torch.Tensor) -> float:
    """`shape_top1` of the model in training on held-out drawings."""
    model.eval()
    txt = F.normalize(model.encode_text(tok([f"a {c}" for c in SHAPES])), dim=-1)
    img = torch.cat([F.normalize(model.encode_image(to_input(images[i:i + 256])), dim=-1)
                     for i in range(0, len(images), 256)])
    model.train()
    return shape_top1(img.numpy(), txt.numpy(), labels.numpy())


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
    """Short searches with the current model: their winners' drawings and the judge's soft targets for them."""
    from clipswarm_gcs.formation.params import SearchParams
    from clipswarm_gcs.formation.render import Drawer
    from clipswarm_gcs.formation.scorers.bundled import scorer_from
    from clipswarm_gcs.formation.search import search

    scorer = scorer_from(model, config, precision="fp32")
    images, targets = [], []
    names = list(SHAPES)
    for name in args.mine_shapes:
        contour = "hull" if SHAPES[name].convex else "alpha"
        params = SearchParams.scaled(400, robots=int(rng.choice([40, 70, 70])),
                                     iterations=args.mine_iterations, contour=contour)
        found = []
        search(caption(name, rng, fillers=0.0), scorer, params, seed=int(rng.integers(1 << 30)),
               progress=lambda it: found.append(it.best_positions))
        forms = np.stack(found[1::2])  # B every other iteration: several distinct winners per search
        ious = contour_ious(forms, contour)
        images.append(Drawer(IMAGE_SIZE, contour).draw(forms).images.copy())
        targets.append(soft_targets(ious))
        verdict = [CLASSES[j][:6] for j in targets[-1].argmax(1)]
        print(f"  mined {name:18s} {contour:5s} own IoU {ious[:, names.index(name)].max():.2f} -> {verdict}",
              flush=True)
    model.train().requires_grad_(True)
    return np.concatenate(images), np.concatenate(targets)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=1500, help="optimiser steps (warm-up, then cosine decay)")
    ap.add_argument("--lr", type=float, default=1e-3, help="peak learning rate")
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--resume", action="store_true",
                    help="start from the checkpoint in the package (for --rounds after a finished run)")
    ap.add_argument("--rounds", type=int, default=2, help="search-hardening rounds after the main run")
    ap.add_argument("--round-steps", type=int, default=200)
    ap.add_argument("--mine-shapes", nargs="+", default=["drop", "diamond", "circle", "kite", "house", "square",
                                                         "triangle", "inverted triangle", "hexagon", "star",
                                                         "pentagon", "octagon", "heart", "letter T"],
                    help="shapes searched for in each round (default: the paper's nine and five more)")
    ap.add_argument("--mine-iterations", type=int, default=16)
    ap.add_argument("--save-every", type=int, default=100)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()

    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    vocab = caption_vocabulary()
    tok = WordTokenizer(vocab, 16)
    config = {"name": "shape-clip", "version": 4, "model_cfg": model_config(tok.vocab_size), "vocab": vocab,
              "image_norm": {"size": IMAGE_SIZE, "mean": MEAN, "std": STD}, "classes": list(CLASSES),
              "train": {"seed": args.seed, "batch": args.batch, "steps": args.steps, "lr": args.lr,
                        "rounds": args.rounds}}
    model = build_model(config["model_cfg"])
    if args.resume:
        from safetensors.torch import load_file
        model.load_state_dict(load_file(str(WEIGHTS_PATH)))
    print(f"{sum(p.numel() for p in model.parameters()) / 1e6:.2f} M parameters, vocabulary {tok.vocab_size}")

    held_data = FormationData(IMAGE_SIZE, seed=10_000 + args.seed)
    held = [held_data.sample(64) for _ in range(16)]
    held_x = torch.from_numpy(np.concatenate([h.images for h in held]))
    held_y = torch.from_numpy(np.concatenate([h.labels for h in held]))
    t0 = time.time()

    def run(steps: int, lr: float, stage: int, extra: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """Stage 0 (the main run) or hardening round `stage`: one schedule with a fresh optimiser and its own
        data stream; `extra` drawings (mined winners) join every batch."""
        tag = f"round{stage}" if stage else "main"
        stage_seed = args.seed + 100 * (stage + 1)
        rng = np.random.default_rng(stage_seed)
        loader = iter(torch.utils.data.DataLoader(Stream(stage_seed, args.batch // 2), batch_size=None,
                                                  num_workers=1, prefetch_factor=4))
        with torch.no_grad():  # a resumed model starts its anchors at its own class captions
            start = (model.encode_text(tok([f"a {c}" for c in CLASSES])) if args.resume or extra is not None
                     else torch.randn(len(CLASSES), config["model_cfg"]["embed_dim"]) * 0.1)
        anchors = torch.nn.Parameter(start.clone())
        decay = [p for n, p in model.named_parameters() if p.ndim >= 2 and "embedding" not in n]
        other = [p for n, p in model.named_parameters() if not (p.ndim >= 2 and "embedding" not in n)]
        opt = torch.optim.AdamW([{"params": decay, "weight_decay": 0.05},
                                 {"params": other + [anchors], "weight_decay": 0.0}], lr=lr, betas=(0.9, 0.98))
        warm = min(200, steps // 10)
        for step in range(1, steps + 1):
            for g in opt.param_groups:
                g["lr"] = lr * min(1.0, step / max(warm, 1)) * 0.5 * (1 + math.cos(math.pi * step / steps))
            a, b = next(loader), next(loader)
            x, y = torch.cat([a[0], b[0]]), torch.cat([a[1], b[1]])
            if extra is not None:
                pick = rng.integers(len(extra[1]), size=args.batch // 4)
                x = torch.cat([x, torch.from_numpy(extra[0][pick])])
                y = torch.cat([y, torch.from_numpy(extra[1][pick])])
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

    if not args.resume:
        run(args.steps, args.lr, 0)
    rng = np.random.default_rng(args.seed)
    mined_x = np.zeros((0, IMAGE_SIZE, IMAGE_SIZE), np.uint8)
    mined_t = np.zeros((0, len(CLASSES)), np.float32)
    for r in range(1, args.rounds + 1):
        x, t = mine(model, config, rng, args)
        mined_x, mined_t = np.concatenate([mined_x, x]), np.concatenate([mined_t, t])
        run(args.round_steps, args.lr * 0.3, r, (mined_x, mined_t))
    print(f"done in {(time.time() - t0) / 60:.1f} min; wrote {WEIGHTS_PATH} and {CONFIG_PATH}")


if __name__ == "__main__":
    main()
