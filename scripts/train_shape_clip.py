"""Train the bundled shape CLIP from generated formation drawings only, and write it into the package.

    python scripts/train_shape_clip.py --seed 0        # version 4, then versions 5, 6 and the shipped 7:
    python scripts/train_shape_clip.py --resume --rounds 2 --mine-method race --stability 1
    python scripts/train_shape_clip.py --seed 1 --resume --mine-method race --mine-budget 8000 --stability 1
    python scripts/train_shape_clip.py --seed 2 --resume --mine-method race --mine-budget 8000 --stability 1 \
        --mine-shapes star house kite star house drop diamond circle square triangle "inverted triangle" \
        hexagon pentagon heart

Every step trains on fresh judged drawings from `training_data.FormationData`
(shapes, morphs between shapes, scatters and blobs in the search's own style),
each with the judge's soft target over the classes. The loss is the soft
cross-entropy of each image against one caption per class (the rival set the
scorer's margin uses, worded afresh every step from the templates and
synonyms), plus both towers against learned per-class anchors.

`--rounds` hardens the model against the search: it runs short searches with
the current model, lets the contour-IoU judge label their winners, and keeps
training on fresh drawings plus all winners mined so far (`--mine-method`:
the paper's search at n 400, or race, the search that exploits the model most).

`--stability` adds a term that asks every drawing's class log-probabilities to
stay put when the whole formation moves by under a pixel (`SHIFT`): a score that
jumps at that scale gives the search raster luck to climb instead of shape.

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

from clipswarm_gcs.formation.render import Drawer
from clipswarm_gcs.formation.scorers.bundled import CONFIG_PATH, WEIGHTS_PATH, WordTokenizer, build_model
from clipswarm_gcs.formation.training_data import (CLASSES, SHAPES, FormationData, caption, caption_vocabulary,
                                                   contour_ious, shape_top1, soft_targets)
from clipswarm_gcs.formation.types import CANVAS

IMAGE_SIZE = 96
FIRST_VERSION = 4
"""The version a run from scratch writes (the recipe of version 4); a resumed run writes its start's plus one."""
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


SHIFT = 1.0
"""Largest whole-formation shift of a drawing's twin, per coordinate, canvas units (about a pixel at 96 px)."""


def shifted_twins(formations: np.ndarray, contour: str, rng: np.random.Generator) -> np.ndarray:
    """Drawings of the formations moved as a whole by under a pixel: the same shape, which must score the same."""
    moved = np.clip(formations + rng.uniform(-SHIFT, SHIFT, (len(formations), 1, 2)), 0.0, CANVAS)
    return Drawer(IMAGE_SIZE, contour).draw(moved).images.copy()


class Stream(torch.utils.data.IterableDataset):
    """Judged drawings and their shifted twins, one chunk (one robot count, one contour kind) at a time, in a
    worker process."""

    def __init__(self, seed: int, chunk: int) -> None:
        self.seed, self.chunk = seed, chunk

    def __iter__(self):
        data = FormationData(IMAGE_SIZE, seed=self.seed)
        rng = np.random.default_rng(self.seed + 1)
        while True:
            s = data.sample(self.chunk)
            twins = shifted_twins(s.formations, s.contour, rng)
            yield torch.from_numpy(s.images), torch.from_numpy(s.targets), torch.from_numpy(twins)


def to_input(images: torch.Tensor) -> torch.Tensor:
    """uint8 (n, s, s) -> normalised (n, 3, s, s) float, as `ClipScorer.prepare` does."""
    mean = torch.tensor(MEAN).view(1, 3, 1, 1)
    std = torch.tensor(STD).view(1, 3, 1, 1)
    return (images.unsqueeze(1).float() / 255.0 - mean) / std


ANCHOR_SCALE = 20.0


def soft_cross_entropy(logits: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    return -(targets * logits.log_softmax(1)).sum(1).mean()


def loss_fn(model, anchors: torch.Tensor, tok: WordTokenizer, images: torch.Tensor, targets: torch.Tensor,
            rng: np.random.Generator, twins: torch.Tensor | None = None, stability: float = 0.0,
            caption_sets: int = 2) -> torch.Tensor:
    """Images against every class's caption (soft targets) + both towers against per-class anchors
    (+ `stability` x how far each image's class log-probabilities move in its shifted twin).

    Each step words every class afresh `caption_sets` times (templates,
    synonyms, filler words), so all paraphrases of a class learn one embedding.
    The anchors (one learned unit vector per class, used only in training)
    pull both towers apart by class from the first step; without them a
    from-scratch CLIP's embeddings start nearly identical and the contrastive
    terms alone move them very slowly on this compute budget.

    The stability term is what the search needs of a score: near its best, a
    score that jumps when the formation moves by a fraction of a pixel hands
    the search raster luck to climb instead of shape (the scorer's margins
    are log-probabilities, so it compares those).
    """
    k = len(CLASSES)
    texts = [caption(c, rng, fillers=0.15 if j else 0.0) for j in range(caption_sets) for c in CLASSES]
    both = images if twins is None else torch.cat([images, twins])
    embedded = F.normalize(model.encode_image(to_input(both)), dim=-1)
    img = embedded[:len(images)]
    txt = F.normalize(model.encode_text(tok(texts)), dim=-1)
    scale = model.logit_scale.exp().clamp(max=100)
    classes = sum(soft_cross_entropy(scale * img @ txt[j * k:(j + 1) * k].T, targets)
                  for j in range(caption_sets)) / caption_sets
    a = F.normalize(anchors, dim=-1)
    anchor = (soft_cross_entropy(ANCHOR_SCALE * img @ a.T, targets)
              + F.cross_entropy(ANCHOR_SCALE * txt @ a.T, torch.arange(k).repeat(caption_sets)))
    if twins is None:
        return classes + anchor
    logp = (scale * embedded @ txt[:k].T).log_softmax(1)
    return classes + anchor + stability * ((logp[:len(images)] - logp[len(images):]) ** 2).mean()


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


def mine(model, config: dict, rng: np.random.Generator, args) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Short searches with the current model: their winners' drawings, the judge's soft targets for them and
    their shifted twins."""
    from clipswarm_gcs.formation.params import SearchParams
    from clipswarm_gcs.formation.scorers.bundled import scorer_from
    from clipswarm_gcs.formation.search import search

    scorer = scorer_from(model, config, precision="fp32")
    images, targets, twins = [], [], []
    names = list(SHAPES)
    for name in args.mine_shapes:
        contour = "hull" if SHAPES[name].convex else "alpha"
        robots = int(rng.choice([40, 70, 70]))
        if args.mine_method == "race":  # its winners from iteration 4 on, every other
            params, first = SearchParams(robots=robots, contour=contour, method="race", budget=args.mine_budget), 4
        else:
            params, first = SearchParams.scaled(400, robots=robots, iterations=args.mine_iterations,
                                                contour=contour, method="paper"), 1
        found = []
        search(caption(name, rng, fillers=0.0), scorer, params, seed=int(rng.integers(1 << 30)),
               progress=lambda it: found.append(it.best_positions))
        forms = np.stack(found[first::2])  # B every other iteration: several distinct winners per search
        ious = contour_ious(forms, contour)
        images.append(Drawer(IMAGE_SIZE, contour).draw(forms).images.copy())
        twins.append(shifted_twins(forms, contour, rng))
        targets.append(soft_targets(ious))
        verdict = [CLASSES[j][:6] for j in targets[-1].argmax(1)]
        print(f"  mined {name:18s} {contour:5s} own IoU {ious[:, names.index(name)].max():.2f} -> {verdict}",
              flush=True)
    model.train().requires_grad_(True)
    return np.concatenate(images), np.concatenate(targets), np.concatenate(twins)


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
    ap.add_argument("--mine-method", choices=["paper", "race"], default="paper",
                    help="the search whose winners a round mines: paper (n 400) or race")
    ap.add_argument("--mine-iterations", type=int, default=16, help="--mine-method paper: its iterations")
    ap.add_argument("--mine-budget", type=int, default=3000, help="--mine-method race: its evaluations")
    ap.add_argument("--stability", type=float, default=0.0,
                    help="weight of the shift-stability term in every step (0: none)")
    ap.add_argument("--save-every", type=int, default=100)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()

    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    vocab = caption_vocabulary()
    tok = WordTokenizer(vocab, 16)
    train = {"seed": args.seed, "batch": args.batch, "steps": 0 if args.resume else args.steps, "lr": args.lr,
             "rounds": args.rounds, "round_steps": args.round_steps, "mine_method": args.mine_method,
             "mine_shapes": args.mine_shapes, "stability": args.stability,
             **({"mine_budget": args.mine_budget} if args.mine_method == "race" else
                {"mine_iterations": args.mine_iterations})}
    config = {"name": "shape-clip", "version": FIRST_VERSION, "model_cfg": model_config(tok.vocab_size), "vocab": vocab,
              "image_norm": {"size": IMAGE_SIZE, "mean": MEAN, "std": STD}, "classes": list(CLASSES), "train": train}
    model = build_model(config["model_cfg"])
    if args.resume:
        from safetensors.torch import load_file
        previous = json.loads(CONFIG_PATH.read_text())
        train["resumed_from"] = previous["train"]  # the run this one continues
        config["version"] = previous["version"] + 1
        model.load_state_dict(load_file(str(WEIGHTS_PATH)))
    print(f"{sum(p.numel() for p in model.parameters()) / 1e6:.2f} M parameters, vocabulary {tok.vocab_size}")

    held_data = FormationData(IMAGE_SIZE, seed=10_000 + args.seed)
    held = [held_data.sample(64) for _ in range(16)]
    held_x = torch.from_numpy(np.concatenate([h.images for h in held]))
    held_y = torch.from_numpy(np.concatenate([h.labels for h in held]))
    t0 = time.time()

    def run(steps: int, lr: float, stage: int, extra: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
            ) -> None:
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
            x, y, xt = (torch.cat([a[i], b[i]]) for i in range(3))
            if extra is not None:
                pick = rng.integers(len(extra[1]), size=args.batch // 4)
                x, y, xt = (torch.cat([v, torch.from_numpy(e[pick])]) for v, e in zip((x, y, xt), extra))
            loss = loss_fn(model, anchors, tok, x, y, rng, xt if args.stability else None, args.stability)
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
    mined_twins = mined_x.copy()
    for r in range(1, args.rounds + 1):
        x, t, twins = mine(model, config, rng, args)
        mined_x, mined_t = np.concatenate([mined_x, x]), np.concatenate([mined_t, t])
        mined_twins = np.concatenate([mined_twins, twins])
        run(args.round_steps, args.lr * 0.3, r, (mined_x, mined_t, mined_twins))
    print(f"done in {(time.time() - t0) / 60:.1f} min; wrote {WEIGHTS_PATH} and {CONFIG_PATH}")


if __name__ == "__main__":
    main()
