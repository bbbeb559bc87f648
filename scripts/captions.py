"""What the bundled scorer's captions say: templates, filler words, the negatives, and every class worded.

Only training reads this: the scorer at run time words its rivals from the
prompt itself (`bundled.ShapeVocabulary.reworded`).
"""

from __future__ import annotations

import re

import numpy as np

from clipswarm_gcs.formation.scorers.bundled import NEGATIVES as NEGATIVE_NAMES
from clipswarm_gcs.formation.shapes import words

SCATTER, BLOB = NEGATIVE_NAMES  # the scorer's own names for them: its rivals name them so
NEGATIVES: dict[str, tuple[str, ...]] = {
    SCATTER: ("random dots", "scattered points", "a cloud of dots", "random points", "noise", "a random swarm"),
    BLOB: ("a blob", "an irregular shape", "a random shape", "a wobbly outline", "a lumpy shape", "a messy shape"),
}
"""Classes the search must not mistake for a shape; their captions are the scorer's rivals too."""

TEMPLATES: tuple[str, ...] = (
    "{}", "a {}", "the {}", "the contour of a {}", "a shape of a {}", "a {} outline", "the shape of a {}",
    "an outline of a {}", "a {} shape", "a drawing of a {}", "a formation of a {}", "robots forming a {}",
    "drones in the shape of a {}", "a swarm shaped like a {}", "the outline of the {}", "a {} formation",
)
FILLERS: tuple[str, ...] = ("please", "make", "form", "draw", "show", "me", "big", "small", "nice", "simple",
                            "with", "the", "robots", "drones", "swarm", "like", "black", "on", "white")
"""Words a person adds around a shape name; mixed into training captions so they do not derail the text tower."""


class Captions:
    """Captions for every class: its phrases in the templates, sometimes with a filler word."""

    def __init__(self, names: list[str], phrases: list[list[str]]) -> None:
        self.names, self.phrases = names, phrases

    def caption(self, k: int, rng: np.random.Generator, fillers: float = 0.15) -> str:
        """Class `k` worded: its name or one of its phrases, in a template unless the phrase is a sentence
        already; a negative (the last two classes) is named in a template half the time, as the scorer's
        rival captions name it, and otherwise by one of its own captions."""
        ph = self.phrases[k]
        negative = k >= len(self.names) - 2
        if negative:
            phrase = ph[0] if rng.random() < 0.5 else ph[rng.integers(1, len(ph))]
        else:
            phrase = ph[0] if rng.random() < 0.4 else ph[rng.integers(len(ph))]
        if phrase.startswith(("the ", "a ", "an ")) or (negative and phrase != ph[0]):
            text = phrase
        else:
            text = TEMPLATES[rng.integers(len(TEMPLATES))].format(phrase)
            text = re.sub(r"\ba (?=[aeiou])", "an ", text)
        if rng.random() < fillers:
            w = text.split()
            w.insert(int(rng.integers(len(w) + 1)), FILLERS[rng.integers(len(FILLERS))])
            text = " ".join(w)
        return text

    def vocabulary(self) -> list[str]:
        vocab = {w for t in TEMPLATES for w in words(t.format(""))} | set(FILLERS) | {"an"}
        for ph in self.phrases:
            vocab |= {w for p in ph for w in words(p)}
        return sorted(vocab)
