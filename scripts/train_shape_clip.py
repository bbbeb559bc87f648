"""Train the bundled shape CLIP on the shape library's named silhouettes, and write it into the package.

    make train-data                      # the sources: pip `.[train]`, npm @mdi/svg, DejaVu fonts
    mkdir -p .train/v7 && for f in shape_clip.json shape_clip.safetensors; do
        git show 5f32a04:clipswarm_gcs/models/$f > .train/v7/$f; done    # version 7, where version 8 starts
    .venv/bin/python scripts/train_shape_clip.py --start .train/v7 --steps 1300   # version 8 (the shipped one)

Every step trains on fresh judged drawings from `vocabulary_data.VocabularyData`
(robots on and inside every class's outline, morphs from the warm-start shapes,
scatters and blobs, all drawn by the search's own `Drawer`), each with the
judge's soft target over the library's classes. With some 1,500 classes a step
cannot word every class as version 7 did, so the towers meet in learned
per-class anchors: images against all anchors (soft targets), a few hundred
captions against all anchors (their class), and images against those captions
(the margin the scorer takes at run time, over the classes the step worded).

Both towers start from version 7 (`--start`, the last model trained on the 32
geometric shapes alone; `--scratch`: random): its image tower already reads
the search's drawings, and the words the two vocabularies share keep their rows.

`--rounds` then hardens the model against the search, as version 7 was: each
round runs short race searches with the current model (the paper's prompts and
random classes), lets the judge label their winners, and trains on fresh
drawings plus every winner mined so far. `--resume DIR` starts from a checkpoint
of this script and runs only the rounds.

The checkpoint is written into `--out` (the package's models/) every
`--save-every` steps and at the end, with the library's classes, phrases and
drawing kinds.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import load_file, save_file

import shape_library
from clipswarm_gcs.formation.scorers.bundled import (CONFIG_PATH, OUTLINES_PATH, WEIGHTS_PATH, WordTokenizer,
                                                     build_model)
from captions import BLOB, NEGATIVES, SCATTER, Captions
from vocabulary_data import VocabularyData

IMAGE_SIZE = 96
VERSION = 8
MEAN = (1.0, 1.0, 1.0)  # white paper -> 0
STD = (0.5, 0.5, 0.5)
ANCHOR_SCALE = 20.0


def model_config(vocab_size: int) -> dict:
    """open_clip CLIP kwargs: version 7's ModifiedResNet at 96 px and a word-level text tower."""
    return {
        "embed_dim": 128,
        "vision_cfg": {"image_size": IMAGE_SIZE, "layers": [1, 1, 1, 1], "width": 16, "head_width": 32},
        "text_cfg": {"context_length": 16, "vocab_size": vocab_size, "width": 128, "heads": 4, "layers": 2},
    }


class Stream(torch.utils.data.IterableDataset):
    """Judged chunks from a worker process."""

    def __init__(self, seed: int, chunk: int) -> None:
        self.seed, self.chunk = seed, chunk

    def __iter__(self):
        data = VocabularyData(shape_library.load(progress=lambda s: None), IMAGE_SIZE, seed=self.seed)
        while True:
            c = data.sample(self.chunk)
            yield torch.from_numpy(c.images), torch.from_numpy(c.targets), torch.from_numpy(c.meant)


def to_input(images: torch.Tensor) -> torch.Tensor:
    """uint8 (n, s, s) -> normalised (n, 3, s, s) float, as `ClipScorer.prepare` does."""
    mean = torch.tensor(MEAN).view(1, 3, 1, 1)
    std = torch.tensor(STD).view(1, 3, 1, 1)
    return (images.unsqueeze(1).float() / 255.0 - mean) / std


def soft_cross_entropy(logits: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    return -(targets * logits.log_softmax(1)).sum(1).mean()


def loss_fn(model, anchors, tok, caps: Captions, images, targets, meant, rng, extra_classes: int) -> torch.Tensor:
    """Images and captions against every class's anchor, and images against the step's captions."""
    k = len(caps.names)
    worded = np.unique(np.concatenate([meant.numpy(), rng.integers(k, size=extra_classes)]))
    ids = torch.from_numpy(worded)
    txt = F.normalize(model.encode_text(tok([caps.caption(int(c), rng) for c in worded])), dim=-1)
    img = F.normalize(model.encode_image(to_input(images)), dim=-1)
    a = F.normalize(anchors, dim=-1)
    anchor = soft_cross_entropy(ANCHOR_SCALE * img @ a.T, targets) + F.cross_entropy(ANCHOR_SCALE * txt @ a.T, ids)
    sub = targets[:, ids]
    covered = sub.sum(1) > 0.5
    scale = model.logit_scale.exp().clamp(max=100)
    clip = soft_cross_entropy(scale * img[covered] @ txt.T, sub[covered] / sub[covered].sum(1, keepdim=True))
    return anchor + clip


@torch.no_grad()
def top1(model, tok, caps: Captions, images: torch.Tensor, meant: torch.Tensor) -> float:
    """Zero-shot top-1 of held drawings of shapes over one caption per class ("a {name}")."""
    model.eval()
    k = len(caps.names) - 2
    txt = torch.cat([F.normalize(model.encode_text(tok([f"a {caps.phrases[c][0]}" for c in range(i, min(k, i + 512))])),
                                 dim=-1) for i in range(0, k, 512)])
    img = torch.cat([F.normalize(model.encode_image(to_input(images[i:i + 256])), dim=-1)
                     for i in range(0, len(images), 256)])
    model.train()
    keep = meant < k
    return float(((img[keep] @ txt.T).argmax(1) == meant[keep]).float().mean())


def save(model, config: dict, step: int, extra: dict, out: Path) -> None:
    """Weights and config into `out` (the package's models/ by default), each replaced whole."""
    out.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().contiguous().clone() for k, v in model.state_dict().items()}
    tmp = out / (WEIGHTS_PATH.name + ".tmp")
    save_file(state, str(tmp), metadata={"step": str(step)})
    tmp.chmod(0o644)
    tmp.replace(out / WEIGHTS_PATH.name)
    tmp = out / (CONFIG_PATH.name + ".tmp")
    tmp.write_text(json.dumps({**config, "train": {**config["train"], **extra, "step": step}}, indent=None))
    tmp.replace(out / CONFIG_PATH.name)  # readers (a search started meanwhile) never see half a file


def from_version_7(model, tok: WordTokenizer, old_config: dict, old_state: dict) -> int:
    """Copy version 7's towers into the new model; its word rows go to the same words. Returns rows copied."""
    state = model.state_dict()
    for name, value in old_state.items():
        if name in state and state[name].shape == value.shape:
            state[name] = value
    old_tok = WordTokenizer(old_config["vocab"], old_config["model_cfg"]["text_cfg"]["context_length"])
    emb = state["token_embedding.weight"]
    copied = 0
    for w, i in tok.stoi.items():
        j = old_tok.stoi.get(w)
        if j is not None:
            emb[i] = old_state["token_embedding.weight"][j]
            copied += 1
    model.load_state_dict(state)
    return copied


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=1500, help="optimiser steps (warm-up, then cosine decay)")
    ap.add_argument("--lr", type=float, default=1e-3, help="peak learning rate")
    ap.add_argument("--batch", type=int, default=128, help="drawings a step")
    ap.add_argument("--extra-classes", type=int, default=256, help="classes worded a step beyond the batch's own")
    ap.add_argument("--start", type=Path, default=WEIGHTS_PATH.parent, help="version 7's folder (its two files)")
    ap.add_argument("--scratch", action="store_true", help="random towers instead of version 7's")
    ap.add_argument("--resume", type=Path, help="a checkpoint folder of this script: skip the main run")
    ap.add_argument("--rounds", type=int, default=0, help="search-hardening rounds after the main run")
    ap.add_argument("--round-steps", type=int, default=150)
    ap.add_argument("--mine-budget", type=int, default=3000, help="evaluations of each mining search")
    ap.add_argument("--mine-searches", type=int, default=16, help="mining searches a round")
    ap.add_argument("--save-every", type=int, default=100)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", type=Path, default=WEIGHTS_PATH.parent, help="where the model goes (the package)")
    args = ap.parse_args()

    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    lib = shape_library.load()
    names = [c.name for c in lib.classes] + [SCATTER, BLOB]
    phrases = [c.phrases for c in lib.classes] + [[n, *NEGATIVES[n]] for n in (SCATTER, BLOB)]
    caps = Captions(names, phrases)
    vocab = caps.vocabulary()
    tok = WordTokenizer(vocab, 16)
    train = {"seed": args.seed, "batch": args.batch, "steps": 0 if args.resume else args.steps, "lr": args.lr,
             "extra_classes": args.extra_classes, "from_version_7": not args.scratch, "rounds": args.rounds,
             "round_steps": args.round_steps, "mine_budget": args.mine_budget, "mine_searches": args.mine_searches,
             "library": lib.counts, "sources": shape_library.source_versions()}
    config = {"name": "shape-clip", "version": VERSION, "model_cfg": model_config(tok.vocab_size), "vocab": vocab,
              "image_norm": {"size": IMAGE_SIZE, "mean": MEAN, "std": STD}, "classes": names,
              "shapes": [{"name": c.name, "phrases": c.phrases, "convex": c.convex} for c in lib.classes],
              "train": train}
    outlines = [c.polygons[0] for c in lib.classes]
    args.out.mkdir(parents=True, exist_ok=True)
    shape_library.save_outlines(lib.classes, args.out / OUTLINES_PATH.name)  # the warm start's drawings
    model = build_model(config["model_cfg"])
    if args.resume:
        previous = json.loads((args.resume / CONFIG_PATH.name).read_text())
        if previous["vocab"] != vocab or previous["classes"] != names:
            raise SystemExit(f"{args.resume} was trained on another library; train it afresh")
        train["resumed_from"] = previous["train"]
        model.load_state_dict(load_file(str(args.resume / WEIGHTS_PATH.name)))
    elif not args.scratch:
        old = json.loads((args.start / CONFIG_PATH.name).read_text())
        if old["version"] != 7:
            raise SystemExit(f"{args.start} holds version {old['version']}, not 7: see this script's help")
        state = load_file(str(args.start / WEIGHTS_PATH.name))
        print(f"from version 7: {from_version_7(model, tok, old, state)} word rows kept")
    print(f"{sum(p.numel() for p in model.parameters()) / 1e6:.2f} M parameters, vocabulary {tok.vocab_size}, "
          f"{len(names)} classes")

    held_data = VocabularyData(lib, IMAGE_SIZE, seed=10_000 + args.seed)
    held = [held_data.sample(64) for _ in range(8)]
    held_x = torch.from_numpy(np.concatenate([h.images for h in held]))
    held_m = torch.from_numpy(np.concatenate([h.meant for h in held]))
    t0 = time.time()

    def run(steps: int, lr: float, tag: str, stream_seed: int,
            extra: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        """One schedule (warm-up, cosine decay) with a fresh optimiser and data stream; `extra` (mined
        drawings and their targets) joins every batch."""
        rng = np.random.default_rng(stream_seed)
        loader = iter(torch.utils.data.DataLoader(Stream(stream_seed, args.batch // 2), batch_size=None,
                                                  num_workers=args.workers, prefetch_factor=4))
        with torch.no_grad():  # a trained model starts its anchors at its own class captions
            start = (torch.cat([model.encode_text(tok([f"a {p[0]}" for p in phrases[i:i + 512]]))
                                for i in range(0, len(names), 512)]) if tag != "main" or args.resume
                     else torch.randn(len(names), config["model_cfg"]["embed_dim"]) * 0.1)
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
            x, y, m = (torch.cat([a[i], b[i]]) for i in range(3))
            if extra is not None:
                pick = rng.integers(len(extra[1]), size=args.batch // 4)
                ex, ey = torch.from_numpy(extra[0][pick]), torch.from_numpy(extra[1][pick])
                x, y, m = torch.cat([x, ex]), torch.cat([y, ey]), torch.cat([m, ey.argmax(1)])
            loss = loss_fn(model, anchors, tok, caps, x, y, m, rng, args.extra_classes)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
            opt.step()
            if step % 25 == 0:
                print(f"{tag} step {step}/{steps} loss {loss.item():.3f} {time.time() - t0:.0f}s", flush=True)
            if step % args.save_every == 0 or step == steps:
                acc = top1(model, tok, caps, held_x, held_m)
                print(f"{tag} step {step}: held drawings, top-1 over {len(names) - 2} classes {acc:.3f}", flush=True)
                save(model, config, step, {"stage": tag, "held_top1": acc, "minutes": (time.time() - t0) / 60},
                     args.out)

    if not args.resume:
        run(args.steps, args.lr, "main", args.seed + 100)
    rng = np.random.default_rng(args.seed + 7)
    mined_x = np.zeros((0, IMAGE_SIZE, IMAGE_SIZE), np.uint8)
    mined_t = np.zeros((0, len(names)), np.float32)
    for r in range(1, args.rounds + 1):
        x, t = mine(model, config, outlines, held_data.judge, names, rng, args)
        mined_x, mined_t = np.concatenate([mined_x, x]), np.concatenate([mined_t, t])
        run(args.round_steps, args.lr * 0.3, f"round{r}", args.seed + 100 * (r + 1), (mined_x, mined_t))
    print(f"done in {(time.time() - t0) / 60:.1f} min; wrote {args.out}")


MINE_PROMPTS = ("a diamond", "a circle", "the contour of a drop", "the contour of a kite", "a hexagon", "a square",
                "a triangle", "a star", "the contour of a house")
"""The paper's nine prompts: half of every round's mining searches; the other half names random classes."""


def mine(model, config: dict, outlines: list[np.ndarray], judge, names: list[str], rng: np.random.Generator, args) -> tuple[np.ndarray, np.ndarray]:
    """Short race searches with the current model: their winners' drawings and the judge's soft targets."""
    from clipswarm_gcs.formation.params import SearchParams
    from clipswarm_gcs.formation.render import Drawer
    from clipswarm_gcs.formation.scorers.bundled import scorer_from
    from clipswarm_gcs.formation.search import search

    scorer = scorer_from(copy.deepcopy(model), config, outlines, precision="fp32")  # it folds its copy
    images, targets = [], []
    half = args.mine_searches // 2
    prompts = [*map(str, rng.choice(MINE_PROMPTS, half)), *(f"a {names[k]}" for k in rng.integers(len(names) - 2, size=half))]
    for prompt in prompts:
        contour = scorer.suggested_contour(prompt)
        params = SearchParams(robots=int(rng.choice([40, 70, 70])), contour=contour, method="race",
                              budget=args.mine_budget)
        found = []
        search(prompt, scorer, params, seed=int(rng.integers(1 << 30)), progress=lambda it: found.append(it.best_positions))
        forms = np.stack(found[4::2] or found[-1:])  # every other iteration's best from the fourth: distinct winners
        t = judge.soft_targets(judge.ious(forms, contour))
        images.append(Drawer(IMAGE_SIZE, contour).draw(forms).images.copy())
        targets.append(t)
        own = scorer.vocabulary.find(prompt)[0]
        print(f"  mined {prompt!r:28s} {contour:5s} own share {t[:, own].max():.2f}, judged "
              f"{[names[j][:10] for j in t.argmax(1)][:4]}", flush=True)
    return np.concatenate(images), np.concatenate(targets)


if __name__ == "__main__":
    main()
