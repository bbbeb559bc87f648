"""Scorers (Algorithm 1, step 4): how well each drawing matches the prompt, behind one small interface.

The search only ever sees a `Scorer`: it asks for its image size, draws the
population at that size (so no scorer has to resize) and hands over batches of
uint8 drawings. Anything with these four members plugs in: an open_clip model
(`openclip.ClipScorer`), the bundled offline model (`bundled.load_bundled`) and
the IoU test scorer with a known optimum (`iou.IouScorer`). A scorer whose
score has a gradient in the drawing's pixels is `Differentiable` (the CLIP
ones are, the IoU one is not): searches may then climb it. A scorer may also
say `sees_colour = True` (open_clip models do): the formation's light colour is
then the model's choice, from `encode_images` and `encode_texts` (`formation.colour`). And it may say
how many `lanes` it scores best in at once, with a `lane_start()` to run in each lane's thread
(`formation.evaluate`: the CLIP scorers run a lane a core on a CPU).

`make_scorer` turns a `--clip` spec into a scorer. It checks what it can
(spec syntax, that a checkpoint file exists) before importing torch, so that
typing mistakes fail in a fraction of a second.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from clipswarm_gcs.errors import UserError

PRECISIONS: tuple[str, ...] = ("auto", "fp32", "bf16")
CHECKPOINT_SUFFIXES: tuple[str, ...] = (".safetensors", ".pt", ".pth", ".bin")
IOU_SPEC = "iou"
"""`--clip iou`: the IoU test scorer (the shape named in the prompt is its target)."""


@runtime_checkable
class Scorer(Protocol):
    """Scores drawings against one prompt: higher is a better match."""

    id: str
    """What scored, as recorded in formation.json: e.g. "ViT-B-32:openai", "bundled:shape-clip", "iou:square"."""
    image_size: int
    """Side of the square drawings `score` expects; the search draws at exactly this size."""

    def set_prompt(self, text: str) -> None:
        """Fix the prompt all later `score` calls compare with (embedded once, here)."""

    def score(self, images: np.ndarray) -> np.ndarray:
        """(n, image_size, image_size) uint8 drawings (255 white) -> (n,) float scores."""


@runtime_checkable
class Differentiable(Scorer, Protocol):
    """A scorer whose score has a gradient in its drawing's pixels: searches may then climb it (`slope.Slope`)."""

    def pixel_gradient(self, images: np.ndarray) -> np.ndarray:
        """(n, image_size, image_size) uint8 drawings -> (n, image_size, image_size) float32: each score's
        derivative by each pixel's gray level."""


def make_scorer(spec: str | None, precision: str = "auto", device: str | None = None) -> Scorer:
    """The scorer a `--clip` spec names.

    - None: the bundled offline model;
    - "NAME:TAG": open_clip model NAME with pretrained weights TAG (needs the model hub or its cache);
    - "NAME:/path/to/weights.safetensors" (or .pt, .pth, .bin): NAME with local weights;
    - "iou": the IoU test scorer, whose target is the shape the prompt names.

    `device` None means CUDA when present, else CPU; `precision` "auto" means bf16
    autocast where the device computes bf16 natively, else fp32.
    """
    if precision not in PRECISIONS:
        raise UserError(f"unknown precision {precision!r}; use one of: {', '.join(PRECISIONS)}")
    if spec == IOU_SPEC:
        from clipswarm_gcs.formation.scorers.iou import IouScorer

        return IouScorer()
    if spec is None:
        try:
            from clipswarm_gcs.formation.scorers.bundled import load_bundled
        except ImportError as err:  # the module, or its load_bundled, is not there (not: a dependency of it)
            if not (err.name or "").endswith("scorers.bundled"):
                raise
            raise UserError("the bundled model is missing from this install; pass an open_clip model, "
                            "e.g. --clip ViT-B-32:/path/to/open_clip_pytorch_model.bin") from None
        return load_bundled(precision, device)
    name, source = parse_clip_spec(spec)
    from clipswarm_gcs.formation.scorers.openclip import ClipScorer

    return ClipScorer.from_spec(name, source, precision=precision, device=device)


def parse_clip_spec(spec: str) -> tuple[str, str | Path]:
    """"NAME:TAG" -> (NAME, TAG); "NAME:/path/file.bin" -> (NAME, Path) after checking the file exists."""
    name, sep, source = spec.partition(":")
    name, source = name.strip(), source.strip()
    if not sep or not name or not source:
        raise UserError(f"--clip {spec!r} is not NAME:TAG or NAME:/path/to/weights "
                        f"(e.g. ViT-B-32:openai, ViT-B-32:/models/vit-b-32.safetensors) or '{IOU_SPEC}'")
    looks_like_path = ("/" in source or "\\" in source or source.startswith(("~", "."))
                       or source.lower().endswith(CHECKPOINT_SUFFIXES))
    if not looks_like_path:
        return name, source
    path = Path(source).expanduser()
    if not path.is_file():
        raise UserError(f"checkpoint file {path} does not exist; pass an existing "
                        f"{'/'.join(CHECKPOINT_SUFFIXES)} file or a pretrained tag (e.g. {name}:openai)")
    if path.suffix.lower() not in CHECKPOINT_SUFFIXES:
        raise UserError(f"checkpoint {path} is not a {'/'.join(CHECKPOINT_SUFFIXES)} file")
    return name, path.resolve()
