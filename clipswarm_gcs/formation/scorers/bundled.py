"""The bundled scorer: a small CLIP trained on formation drawings, shipped in the package, offline.

The model is open_clip's own `CLIP` class built from the config in
`clipswarm_gcs/models/shape_clip.json`, so the search scores with it exactly as
with any pretrained open_clip model (`encode_image`, `encode_text`, logit scale).
Its text side reads words, not BPE pieces: a word-level tokenizer over the
caption vocabulary keeps the token table at ~3,000 rows instead of 49,408.

The model knows the named silhouettes of its config (`ShapeVocabulary`: some
1,500 shapes answering to several thousand names, each with the drawing the
search should use). Scoring is the cosine with the prompt minus a soft maximum
over rival captions (the prompt's nearest shapes by the text tower, a random
scatter, a blob): the search then climbs towards drawings that are the
prompt's shape *rather than* anything like it, instead of towards whatever
drawing happens to have a high raw cosine. The rivals are a fixed number, so
an evaluation costs the same whatever the size of the vocabulary.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Container
from importlib.resources import files
from pathlib import Path
from typing import Any

import numpy as np
import torch

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.formation.params import ContourKind
from clipswarm_gcs.formation.scorers.openclip import ClipScorer, ImageNorm, resolve_device
from clipswarm_gcs.formation.shapes import Shape, words

log = logging.getLogger(__name__)

MODEL_DIR = Path(str(files("clipswarm_gcs") / "models"))
CONFIG_PATH = MODEL_DIR / "shape_clip.json"
WEIGHTS_PATH = MODEL_DIR / "shape_clip.safetensors"
OUTLINES_PATH = MODEL_DIR / "shape_outlines.npz"
SCORER_ID = "bundled:shape-clip"

PAD, SOT, UNK = "<pad>", "<start>", "<unk>"
EOT = "<end>"
NEGATIVES = ("random scatter", "irregular blob")
"""The classes that are no shape: rivals of every prompt."""
RIVALS = 48
"""Nearest shapes a prompt must beat (besides the negatives)."""
WARM_SHAPES = 3
"""Nearest shapes whose drawings seed a search's first population (`known_shapes`)."""


def prompt_words(text: str) -> list[str]:
    """Lower-case words with hyphenated ones split ("upside-down" -> "upside", "down"), as the shape
    library writes its names and phrases, so that either spelling reaches the same tokens."""
    return [part for w in words(text) for part in w.split("-") if part]


def singular(word: str, known: Container[str]) -> str:
    """A plural the model never read as the singular it knows ("cats" -> "cat", "butterflies" ->
    "butterfly", "boxes" -> "box"); a word it knows, or whose singular it does not, as it is. The
    library names things in the singular, and people ask for "two cats"."""
    if word in known or len(word) < 4 or not word.endswith("s"):
        return word
    stems = [word[:-3] + "y"] if word.endswith("ies") else []
    stems += [word[:-2]] if word.endswith("es") else []
    return next((stem for stem in [*stems, word[:-1]] if stem in known), word)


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
        ids = [self.stoi.get(singular(w, self.stoi), self.stoi[UNK]) for w in prompt_words(text)]
        ids = ids[: self.context_length - 2]
        return [self.stoi[SOT], *ids, self.stoi[EOT]]

    def __call__(self, texts: str | list[str], context_length: int | None = None) -> torch.Tensor:
        texts = [texts] if isinstance(texts, str) else list(texts)
        out = torch.zeros(len(texts), context_length or self.context_length, dtype=torch.long)
        for i, t in enumerate(texts):
            ids = self.encode(t)
            out[i, : len(ids)] = torch.tensor(ids)
        return out


class ShapeVocabulary:
    """The shapes the bundled model was trained on: their phrases, and the drawing each wants.

    Phrases are matched as whole words, the longest first ("an upside-down
    triangle" is the inverted triangle, not a triangle).
    """

    def __init__(self, shapes: list[dict[str, Any]], outlines: list[np.ndarray]) -> None:
        if len(outlines) != len(shapes):
            raise ValueError(f"{len(outlines)} outlines for {len(shapes)} shapes")
        self.names = [s["name"] for s in shapes]
        self.phrases = [list(s["phrases"]) for s in shapes]
        self.convex = [bool(s["convex"]) for s in shapes]
        self.outlines = outlines
        """Each shape's silhouette as it was trained on: (k, 2), CCW, area 1, centroid 0, y up (`shapes.Shape`)."""
        self._lookup: dict[tuple[str, ...], int] = {}
        for k, ph in enumerate(self.phrases):
            for p in ph:
                self._lookup.setdefault(tuple(prompt_words(p)), k)  # the trainer gives each phrase one class
        self._words = {w for key in self._lookup for w in key}
        self._longest = max(map(len, self._lookup), default=0)  # some names run to 8 words

    def __len__(self) -> int:
        return len(self.names)

    def find(self, prompt: str) -> tuple[int | None, int, int]:
        """(shape index, start, end): the shape the prompt names and at which of its words, or (None, 0, 0)."""
        w = [singular(word, self._words) for word in prompt_words(prompt)]
        for n in range(min(self._longest, len(w)), 0, -1):
            for i in range(len(w) - n + 1):
                k = self._lookup.get(tuple(w[i:i + n]))
                if k is not None:
                    return k, i, i + n
        return None, 0, 0

    def named_in(self, prompt: str) -> str | None:
        """The name of the shape the prompt names, or None."""
        k = self.find(prompt)[0]
        return None if k is None else self.names[k]

    def shape(self, k: int) -> Shape:
        """Shape `k` as the search's warm start takes it."""
        return Shape(self.names[k], self.outlines[k], convex=self.convex[k])

    def reworded(self, prompt: str, k: int) -> str:
        """The prompt with its shape's words swapped for shape `k`'s name (the prompt's own wording kept)."""
        own, i, j = self.find(prompt)
        w = prompt_words(prompt)
        phrase = self.names[k] if k < len(self) else NEGATIVES[k - len(self)]
        return " ".join([*w[:i], phrase, *w[j:]]) if own is not None else f"a {phrase}"


def build_model(model_cfg: dict[str, Any]) -> torch.nn.Module:
    """An open_clip `CLIP` with random weights from an open_clip-style model config."""
    from open_clip.model import CLIP

    return CLIP(**model_cfg)


def read_config(path: Path = CONFIG_PATH) -> dict[str, Any]:
    """The shipped config: open_clip model config, tokenizer vocabulary, the shapes and their phrases,
    preprocessing.

    Read afresh on every call (a few hundred kB, once per model load), so that no
    caller can change what the next one gets."""
    return json.loads(path.read_text())


def read_outlines(path: Path = OUTLINES_PATH) -> list[np.ndarray]:
    """The shapes' silhouettes in config order, from the npz `shape_library.save_outlines` writes: all
    vertices in one array, cut at `starts`."""
    with np.load(path, allow_pickle=False) as z:
        points, starts = z["points"].astype(np.float64), z["starts"]
    return np.split(points, starts[1:])


def tokenizer_from(config: dict[str, Any]) -> WordTokenizer:
    return WordTokenizer(config["vocab"], config["model_cfg"]["text_cfg"]["context_length"])


class BundledScorer(ClipScorer):
    """`ClipScorer` whose score is the prompt's cosine minus a soft maximum over its rivals' cosines.

    score = cos(prompt) - T * logsumexp(cos(rivals) / T), with T = 1 / logit_scale:
    the log-odds (in cosine units) that the drawing is the prompt's shape rather
    than one of its `RIVALS` nearest shapes, a scatter or a blob. Rivals keep the
    prompt's wording and swap only the shape ("the contour of a drop" -> "the
    contour of a circle"), so the margin measures shape, not phrasing.
    """

    sees_colour = False
    """Trained on black-and-white drawings: it knows no colour, so the colour choice uses its lexicon."""

    def __init__(self, *args: Any, vocabulary: ShapeVocabulary, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.vocabulary = vocabulary
        self._shapes = self.encode_texts([f"a {n}" for n in vocabulary.names])
        """Every shape's caption embedded once: the prompt's nearest rivals are looked up here."""
        self._noted: set[str] = set()  # prompts already said to be out of the vocabulary

    def knows(self, prompt: str) -> bool:
        """True when the prompt names a shape the model was trained on."""
        return self.vocabulary.find(prompt)[0] is not None

    def _nearest(self, prompt: torch.Tensor, count: int, skip: int | None = None) -> list[int]:
        """The `count` shapes whose captions lie nearest an embedded prompt (`skip` left out)."""
        sims = self._shapes @ prompt
        if skip is not None:
            sims[skip] = -2.0
        return sims.topk(min(count, len(self.vocabulary) - (skip is not None))).indices.tolist()

    def _rivals(self, prompt: str, embedded: torch.Tensor) -> list[str]:
        own = self.vocabulary.find(prompt)[0]
        rivals = [*self._nearest(embedded, RIVALS, skip=own), len(self.vocabulary), len(self.vocabulary) + 1]
        return [self.vocabulary.reworded(prompt, k) for k in rivals]

    def _note(self, prompt: str, embedded: torch.Tensor) -> str | None:
        if self.knows(prompt):
            return None
        near = ", ".join(self.vocabulary.names[k] for k in self._nearest(embedded, 5))
        return (f"note: the bundled scorer knows {len(self.vocabulary):,} shapes and none is named in {prompt!r} "
                f"(nearest it knows: {near}); the search goes on, but for open-vocabulary prompts use "
                f"--clip ViT-B-32:openai or a local checkpoint")

    def out_of_vocabulary_note(self, prompt: str) -> str | None:
        """One line for a prompt naming no shape the model knows, with the five its text tower puts nearest
        (None when it names one)."""
        return self._note(prompt, self.encode_texts([prompt])[0])

    def rival_captions(self, prompt: str) -> list[str]:
        """The prompt reworded for its `RIVALS` nearest shapes (its own left out) and the negatives: what it
        must beat."""
        return self._rivals(prompt, self.encode_texts([prompt])[0])

    def known_shapes(self, prompt: str, count: int = WARM_SHAPES) -> list[Shape]:
        """The `count` shapes the text tower puts nearest the prompt, the one it names first: their drawings
        seed the search (`start.initial_population`), which then climbs what the model judges, from the
        outlines the model knows instead of only the five predefined ones."""
        own = self.vocabulary.find(prompt)[0]
        near = self._nearest(self.encode_texts([prompt])[0], count, skip=own)
        return [self.vocabulary.shape(k) for k in ([own, *near][:count] if own is not None else near)]

    def suggested_contour(self, prompt: str) -> ContourKind:
        """The drawing for the prompt's shape: the hull for a convex one, the alpha shape for the rest
        (a concave shape drawn as a hull is a blob)."""
        own = self.vocabulary.find(prompt)[0]
        return "hull" if own is not None and self.vocabulary.convex[own] else "alpha"

    def set_prompt(self, text: str) -> None:
        embedded = self.encode_texts([text])[0]  # once: for the note, the rivals and the score
        note = self._note(text, embedded)
        if note and text not in self._noted:  # the search, the polish and the colour each set the prompt
            self._noted.add(text)
            log.warning(note)
        self._texts = torch.cat([embedded[None], self.encode_texts(self._rivals(text, embedded))])
        self._text = self._texts[0]
        self._temperature = 1.0 / float(self.model.logit_scale.exp())

    def similarity(self, embeddings: torch.Tensor) -> torch.Tensor:
        cos = embeddings @ self._texts.T
        t = self._temperature
        return cos[:, 0] - t * torch.logsumexp(cos[:, 1:] / t, dim=1)


def scorer_from(model: torch.nn.Module, config: dict[str, Any], outlines: list[np.ndarray], precision: str = "fp32",
                device: str | torch.device = "cpu") -> BundledScorer:
    """Wrap a built shape-CLIP model (shipped or in training) and its shapes' outlines as the search's scorer."""
    norm = config["image_norm"]
    return BundledScorer(model, tokenizer_from(config), ImageNorm(norm["size"], tuple(norm["mean"]),
                                                                  tuple(norm["std"])),
                         device=torch.device(device), precision=precision, id=SCORER_ID,
                         vocabulary=ShapeVocabulary(config["shapes"], outlines))


def load_bundled(precision: str = "auto", device: str | None = None) -> BundledScorer:
    """The shipped shape CLIP as a `Scorer`, from package data, with no network.

    `precision` as `openclip.resolve_precision`: "auto" is bf16 only where it
    is native; elsewhere the tiny model runs in fp32, faster there and scoring
    the same.
    """
    from safetensors.torch import load_file

    if not all(p.is_file() for p in (WEIGHTS_PATH, CONFIG_PATH, OUTLINES_PATH)):
        raise UserError(f"the bundled model is missing ({WEIGHTS_PATH.name}, {CONFIG_PATH.name} or "
                        f"{OUTLINES_PATH.name} not in "
                        f"{MODEL_DIR}); reinstall clipswarm-gcs or pass --clip NAME:/path/to/weights")
    config = read_config(CONFIG_PATH)
    model = build_model(config["model_cfg"])
    model.load_state_dict(load_file(str(WEIGHTS_PATH)))
    return scorer_from(model, config, read_outlines(), precision, resolve_device(device))
