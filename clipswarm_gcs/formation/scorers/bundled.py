"""The bundled scorer: a small CLIP trained on formation drawings, shipped in the package, offline.

The model is open_clip's own `CLIP` class built from the config in
`clipswarm_gcs/models/shape_clip.json`, so the search scores with it exactly as
with any pretrained open_clip model (`encode_image`, `encode_text`, logit scale).
Its text side reads words, not BPE pieces: a word-level tokenizer over the
caption vocabulary keeps the token table at ~140 rows instead of 49,408, and
its unknown-word token doubles as the out-of-vocabulary check (`knows`).

Scoring is the cosine with the prompt minus a soft maximum over rival captions
(every other shape, a random scatter, a blob): the search then climbs towards
drawings that are the prompt's shape *rather than* anything else, instead of
towards whatever drawing happens to have a high raw cosine.
"""

from __future__ import annotations

import json
import logging
from importlib.resources import files
from pathlib import Path
from typing import Any

import torch

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.formation.scorers.openclip import ClipScorer, ImageNorm, resolve_device
from clipswarm_gcs.formation.shapes import SHAPES, find_shape, shape_named_in, words
from clipswarm_gcs.formation.training_data import CLASSES

log = logging.getLogger(__name__)

MODEL_DIR = Path(str(files("clipswarm_gcs") / "models"))
CONFIG_PATH = MODEL_DIR / "shape_clip.json"
WEIGHTS_PATH = MODEL_DIR / "shape_clip.safetensors"
SCORER_ID = "bundled:shape-clip"

PAD, SOT, UNK = "<pad>", "<start>", "<unk>"
EOT = "<end>"


class WordTokenizer:
    """Captions -> (n, context) LongTensor of word ids, the shape open_clip tokenizers return.

    Ids: 0 pad, 1 start, 2 unknown word, then the vocabulary, and the end token
    last, so that open_clip's default text pooling (argmax of the token id)
    picks the end token, as it does for CLIP's own BPE vocabulary.
    """

    def __init__(self, vocab: list[str], context_length: int) -> None:
        self.itos = [PAD, SOT, UNK, *vocab, EOT]
        self.stoi = {w: i for i, w in enumerate(self.itos)}
        self.context_length = context_length

    @property
    def vocab_size(self) -> int:
        return len(self.itos)

    def encode(self, text: str) -> list[int]:
        ids = [self.stoi.get(w, self.stoi[UNK]) for w in words(text)][: self.context_length - 2]
        return [self.stoi[SOT], *ids, self.stoi[EOT]]

    def unknown(self, text: str) -> list[str]:
        """The words of `text` the model has never seen."""
        return [w for w in words(text) if w not in self.stoi]

    def __call__(self, texts: str | list[str], context_length: int | None = None) -> torch.Tensor:
        texts = [texts] if isinstance(texts, str) else list(texts)
        out = torch.zeros(len(texts), context_length or self.context_length, dtype=torch.long)
        for i, t in enumerate(texts):
            ids = self.encode(t)
            out[i, : len(ids)] = torch.tensor(ids)
        return out


def build_model(model_cfg: dict[str, Any]) -> torch.nn.Module:
    """An open_clip `CLIP` with random weights from an open_clip-style model config."""
    from open_clip.model import CLIP

    return CLIP(**model_cfg)


def knows(prompt: str) -> bool:
    """True when the bundled model was trained on the shape the prompt names."""
    return shape_named_in(prompt) is not None


def out_of_vocabulary_note(prompt: str) -> str | None:
    """One line for a prompt the bundled model does not know (None when it does)."""
    if knows(prompt):
        return None
    some = ", ".join(list(SHAPES)[:8])
    return (f"note: the bundled scorer knows {len(SHAPES)} shapes ({some}, ...) and none is named in "
            f"{prompt!r}; the search goes on, but for open-vocabulary prompts use --clip ViT-B-32:openai "
            f"or a local checkpoint")


def rival_captions(prompt: str) -> list[str]:
    """The prompt with its shape swapped for every other class: what it must beat, in its own wording.

    Keeping the prompt's template and swapping only the shape means the margin
    measures the shape, not the phrasing. A prompt naming no known shape has no rivals.
    """
    own, i, j = find_shape(prompt)
    if own is None:
        return []
    w = words(prompt)
    return [" ".join([*w[:i], c, *w[j:]]) for c in CLASSES if c != own]


def read_config(path: Path = CONFIG_PATH) -> dict[str, Any]:
    """The shipped config: open_clip model config, tokenizer vocabulary, preprocessing.

    Read afresh on every call (a few kB, once per model load), so that no
    caller can change what the next one gets."""
    return json.loads(path.read_text())


def tokenizer_from(config: dict[str, Any]) -> WordTokenizer:
    return WordTokenizer(config["vocab"], config["model_cfg"]["text_cfg"]["context_length"])


class BundledScorer(ClipScorer):
    """`ClipScorer` whose score is the prompt's cosine minus a soft maximum over its rivals' cosines.

    score = cos(prompt) - T * logsumexp(cos(rivals) / T), with T = 1 / logit_scale:
    the log-odds (in cosine units) that the drawing is the prompt's shape rather
    than another shape, a scatter or a blob. A prompt naming no known shape has
    no rivals and scores by plain cosine, after one line saying so.
    """

    sees_colour = False
    """Trained on black-and-white drawings: it knows no colour, so the colour choice uses its lexicon."""

    def set_prompt(self, text: str) -> None:
        note = out_of_vocabulary_note(text)
        if note:
            log.warning(note)
        texts = [text, *rival_captions(text)]
        self._texts = self.encode_texts(texts)
        self._text = self._texts[0]
        self._temperature = 1.0 / float(self.model.logit_scale.exp())

    def similarity(self, embeddings: torch.Tensor) -> torch.Tensor:
        cos = embeddings @ self._texts.T
        if len(self._texts) == 1:
            return cos[:, 0]
        t = self._temperature
        return cos[:, 0] - t * torch.logsumexp(cos[:, 1:] / t, dim=1)


def scorer_from(model: torch.nn.Module, config: dict[str, Any], precision: str = "fp32",
                device: str | torch.device = "cpu") -> BundledScorer:
    """Wrap a built shape-CLIP model (shipped or in training) as the search's scorer."""
    norm = config["image_norm"]
    return BundledScorer(model, tokenizer_from(config), ImageNorm(norm["size"], tuple(norm["mean"]),
                                                                  tuple(norm["std"])),
                         device=torch.device(device), precision=precision, id=SCORER_ID)


def load_bundled(precision: str = "auto", device: str | None = None) -> BundledScorer:
    """The shipped shape CLIP as a `Scorer`, from package data, with no network.

    `precision` as `openclip.resolve_precision`: "auto" is bf16 only where it
    is native; elsewhere the tiny model runs in fp32, faster there and scoring
    the same.
    """
    from safetensors.torch import load_file

    if not WEIGHTS_PATH.is_file() or not CONFIG_PATH.is_file():
        raise UserError(f"the bundled model is missing ({WEIGHTS_PATH.name} or {CONFIG_PATH.name} not in "
                        f"{MODEL_DIR}); reinstall clipswarm-gcs or pass --clip NAME:/path/to/weights")
    config = read_config(CONFIG_PATH)
    model = build_model(config["model_cfg"])
    model.load_state_dict(load_file(str(WEIGHTS_PATH)))
    return scorer_from(model, config, precision, resolve_device(device))
