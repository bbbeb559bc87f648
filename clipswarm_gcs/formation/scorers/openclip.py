"""The open_clip scorer: cosine similarity of the prompt's embedding with each drawing's (the paper's step 4).

`ClipScorer` wraps an already-built open_clip model, so the same class serves
pretrained tags, local checkpoints and the bundled model. Its hot path never
touches PIL: a batch of uint8 drawings becomes one tensor, is normalised in
torch exactly as the model's own preprocess would (ToTensor's /255, then
Normalize with the model's mean and std; a test holds the two to 1e-5) and is
encoded under `torch.inference_mode`, with bf16 autocast when asked or, for
"auto", where the hardware has native bf16 (`native_bf16`: about 4x faster
than fp32 for ViT-B-32 on CPUs with AMX; embeddings cosine >= 0.9999 to fp32).
A scorer owns its model frozen: a ResNet tower's batch norms are folded into its
convolutions (`fusion.for_inference`), so a model still in training is handed
over as a copy.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from difflib import get_close_matches
from pathlib import Path
from typing import Any

import numpy as np
import open_clip
import torch
import torch.nn.functional as F

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.formation.scorers.fusion import for_inference

_LIBRARY_LOGGERS = ("open_clip", "huggingface_hub", "timm")
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ImageNorm:
    """What the model's preprocess does to a square image: resize to `size`, /255, (x - mean) / std."""

    size: int
    mean: tuple[float, float, float]
    std: tuple[float, float, float]
    interpolation: str = "bicubic"

    @classmethod
    def from_model(cls, model: torch.nn.Module) -> "ImageNorm":
        """Read the preprocess config open_clip attaches to every model it builds (`visual.preprocess_cfg`)."""
        cfg = open_clip.get_model_preprocess_cfg(model)
        size = cfg["size"]
        h, w = (size, size) if isinstance(size, int) else size
        if h != w:
            raise ValueError(f"the scorer needs a square image input, this model takes {h}x{w}")
        return cls(int(h), tuple(cfg["mean"]), tuple(cfg["std"]), cfg.get("interpolation", "bicubic"))


def resolve_device(device: str | None) -> torch.device:
    """CUDA when present and nothing was asked for, else CPU; a named device must exist."""
    if device is None:
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except RuntimeError:
        raise UserError(f"unknown device {device!r}; use cpu or cuda") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise UserError(f"device {device!r} asked for, but CUDA is not available here; use --device cpu")
    return dev


def native_bf16(device: torch.device) -> bool:
    """Whether `device` computes bf16 natively: CUDA with bf16, or a CPU with AMX or AVX512-BF16.

    Elsewhere bf16 autocast is emulated and slower than fp32 (ViT-B-32 on an
    AVX2-only CPU: 0.5 img/s against 3.3 in fp32, scripts/bench_scorer.py), as
    it is on AVX512 CPUs without the BF16 extension, which oneDNN's own
    bf16 check (`mkldnn._is_mkldnn_bf16_supported`) accepts.
    """
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device.type != "cpu":
        return False
    try:
        return bool(torch.cpu._is_amx_tile_supported() or torch.cpu._is_avx512_bf16_supported())
    except AttributeError:  # a torch without these probes: assume emulation
        return False


def resolve_precision(precision: str, device: torch.device) -> str:
    """"auto" -> bf16 where `native_bf16`, else fp32; an explicit fp32 or bf16 is honoured as asked.

    bf16 autocast runs on any CPU, only slower where it is emulated: an explicit
    bf16 there is kept, after one line saying so.
    """
    if precision == "auto":
        return "bf16" if native_bf16(device) else "fp32"
    if precision == "bf16" and not native_bf16(device):
        log.warning(f"note: bf16 is emulated on this {device.type} (no native bf16), so it runs slower than fp32; "
                    f"--precision auto picks fp32 here")
    return precision


@contextmanager
def _quiet_libraries() -> Iterator[None]:
    """Silence open_clip's and the hub client's log lines while loading: failures become one UserError line."""
    loggers = [logging.getLogger(n) for n in _LIBRARY_LOGGERS]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels):
            lg.setLevel(level)


def _first_line(err: BaseException, limit: int = 160) -> str:
    text = str(err).strip().splitlines()
    return (text[0] if text else type(err).__name__)[:limit]


class ClipScorer:
    """Scores uint8 drawings by cosine similarity with one prompt, with any open_clip-style model.

    `model` needs `encode_image` and `encode_text` (an open_clip CLIP does);
    `tokenizer` maps a list of strings to a (t, context) LongTensor.
    """

    sees_colour = True
    """Trained on colour photographs: the formation's colour is the model's choice (`formation.colour`)."""

    def __init__(self, model: torch.nn.Module, tokenizer: Callable[[list[str]], torch.Tensor], norm: ImageNorm,
                 *, device: torch.device | str = "cpu", precision: str = "auto", id: str = "") -> None:
        self.device = torch.device(device)
        self.precision = resolve_precision(precision, self.device)
        self.id = id
        self.image_size = norm.size
        self.norm = norm
        self.model = model.to(self.device).eval().requires_grad_(False)
        self._channels_last = for_inference(self.model, self.device)
        self.tokenizer = tokenizer
        std = torch.tensor(norm.std, dtype=torch.float32, device=self.device).view(1, 3, 1, 1)
        mean = torch.tensor(norm.mean, dtype=torch.float32, device=self.device).view(1, 3, 1, 1)
        # (x / 255 - mean) / std as one fused multiply-add on the uint8 values
        self._scale = 1.0 / (255.0 * std)
        self._shift = -mean / std
        self._text: torch.Tensor | None = None

    @classmethod
    def from_spec(cls, name: str, source: str | Path, *, precision: str = "auto",
                  device: str | None = None) -> "ClipScorer":
        """Build open_clip model `name` with pretrained tag `source` (str) or local weights `source` (Path)."""
        dev = resolve_device(device)
        known = open_clip.list_models()
        if name not in known:
            close = get_close_matches(name, known, n=4, cutoff=0.5) or ["ViT-B-32", "ViT-B-16", "ViT-L-14"]
            raise UserError(f"unknown open_clip model {name!r}; did you mean {', '.join(close)}? "
                            f"({len(known)} models: python -c 'import open_clip; print(open_clip.list_models())')")
        local = isinstance(source, Path)
        if not local:
            tags = open_clip.list_pretrained_tags_by_model(name)
            if source not in tags:
                some = ", ".join(tags[:6]) + (f" and {len(tags) - 6} more" if len(tags) > 6 else "")
                raise UserError(f"open_clip model {name} has no pretrained tag {source!r} (known: {some or 'none'}); "
                                f"or pass a local file: --clip {name}:/path/to/weights.bin")
        model_id = f"{name}:{source}"
        with _quiet_libraries():
            try:
                model = open_clip.create_model(name, pretrained=str(source), device=dev)
                tokenizer = open_clip.get_tokenizer(name)
            except Exception as err:  # a download or a file we could not read: the user's to fix
                if local:
                    raise UserError(f"checkpoint {source} does not load into open_clip model {name}: "
                                    f"{_first_line(err)}") from None
                if not isinstance(err, OSError) and "download" not in str(err).lower():
                    raise
                raise UserError(f"cannot download pretrained weights '{model_id}' (no route to the model hub); "
                                f"pass a local file: --clip {name}:/path/to/open_clip_pytorch_model.bin") from None
        return cls(model, tokenizer, ImageNorm.from_model(model), device=dev, precision=precision, id=model_id)

    @property
    def lanes(self) -> int:
        """How many lanes to score in at once (`formation.evaluate`): on a CPU one a torch thread, each lane on
        one thread of its own (`lane_start`); on a GPU one, which the device keeps busy."""
        return torch.get_num_threads() if self.device.type == "cpu" else 1

    @staticmethod
    def lane_start() -> None:
        """Run in each lane's thread before it scores: torch on that thread alone (the setting is the thread's)."""
        torch.set_num_threads(1)

    def _autocast(self) -> Any:
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.precision == "bf16")

    def prepare(self, images: np.ndarray) -> torch.Tensor:
        """(n, h, w) uint8 gray drawings or (n, h, w, 3) RGB images -> (n, 3, size, size) float32 on the
        device, as the model's preprocess.

        Drawings at the model's size (what the search makes) are not resampled.
        Other sizes are resized in torch with the preprocess's interpolation and
        rounded to uint8 levels like PIL: close to, not bit-equal with, PIL's resize.
        RGB images are what the colour choice shows the model (`formation.colour`).
        """
        x = torch.from_numpy(np.ascontiguousarray(images)).to(self.device, non_blocking=True)
        x = (x.permute(0, 3, 1, 2) if x.ndim == 4 else x.unsqueeze(1)).to(torch.float32)
        if x.shape[-2:] != (self.image_size, self.image_size):
            mode = "bilinear" if self.norm.interpolation == "bilinear" else "bicubic"
            x = F.interpolate(x, size=(self.image_size,) * 2, mode=mode, antialias=True, align_corners=False)
            x = x.clamp_(0, 255).round_()
        return self._layout(torch.addcmul(self._shift, x, self._scale))

    def _layout(self, x: torch.Tensor) -> torch.Tensor:
        return x.contiguous(memory_format=torch.channels_last) if self._channels_last else x

    def encode_prepared(self, x: torch.Tensor) -> torch.Tensor:
        """Prepared images -> (n, d) unit image embeddings (float32)."""
        with torch.inference_mode(), self._autocast():
            feats = self.model.encode_image(x)
        return F.normalize(feats.float(), dim=-1)

    def encode_images(self, images: np.ndarray) -> torch.Tensor:
        """(n, h, w) uint8 drawings or (n, h, w, 3) RGB images -> (n, d) unit image embeddings."""
        return self.encode_prepared(self.prepare(images))

    def encode_texts(self, texts: list[str]) -> torch.Tensor:
        """Captions -> (t, d) unit text embeddings."""
        tokens = self.tokenizer(texts).to(self.device)
        with torch.inference_mode(), self._autocast():
            feats = self.model.encode_text(tokens)
        return F.normalize(feats.float(), dim=-1)

    def set_prompt(self, text: str) -> None:
        self._text = self.encode_texts([text])[0]

    def similarity(self, embeddings: torch.Tensor) -> torch.Tensor:
        """(n, d) unit image embeddings -> (n,) scores: the cosine with the prompt."""
        return embeddings @ self._text

    def score(self, images: np.ndarray) -> np.ndarray:
        if self._text is None:
            raise RuntimeError("call set_prompt before score")
        return self.similarity(self.encode_images(images)).cpu().numpy()

    def pixel_gradient(self, images: np.ndarray) -> np.ndarray:
        """(n, size, size) uint8 drawings -> (n, size, size) float32: each score's derivative by each pixel's
        gray level (0-255), by autograd through the model (`scorers.Differentiable`)."""
        if self._text is None:
            raise RuntimeError("call set_prompt before pixel_gradient")
        if images.ndim != 3 or images.shape[1:] != (self.image_size, self.image_size):
            raise ValueError(f"pixel_gradient takes (n, {self.image_size}, {self.image_size}) gray drawings")
        gray = torch.from_numpy(np.ascontiguousarray(images)).to(self.device).to(torch.float32)
        gray = gray.unsqueeze(1).requires_grad_(True)
        with torch.enable_grad(), self._autocast():
            feats = self.model.encode_image(self._layout(torch.addcmul(self._shift, gray, self._scale)))
            scores = self.similarity(F.normalize(feats.float(), dim=-1))
            (grad,) = torch.autograd.grad(scores.sum(), gray)
        return grad[:, 0].float().cpu().numpy()
