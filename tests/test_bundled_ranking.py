"""The bundled scorer ranks the right caption first for fixed, clean renders of several shapes."""

from __future__ import annotations

import numpy as np
import pytest

from clipswarm_gcs.formation.render import Drawer
from clipswarm_gcs.formation.scorers.bundled import load_bundled
from clipswarm_gcs.formation.shapes import SHAPES, perimeter_points, place
from clipswarm_gcs.formation.training_data import CLASSES

CASES = [("square", "hull"), ("triangle", "hull"), ("inverted triangle", "hull"), ("hexagon", "hull"),
         ("diamond", "hull"), ("drop", "hull"), ("rectangle", "hull"), ("letter L", "alpha"), ("star", "alpha"),
         ("house", "alpha"), ("cross", "alpha"), ("heart", "alpha")]


@pytest.fixture(scope="module")
def scorer():
    return load_bundled("fp32", "cpu")


def _render(scorer, name: str, contour: str) -> np.ndarray:
    pts = place(perimeter_points(SHAPES[name].polygon, 70), 70.0, np.full(2, 50.0))
    return Drawer(scorer.image_size, contour).draw(pts[None]).images.copy()


@pytest.mark.parametrize("name,contour", CASES)
def test_right_caption_ranks_first(scorer, name, contour):
    image = _render(scorer, name, contour)
    captions = [f"a {c}" for c in CLASSES]
    sims = (scorer.encode_images(image) @ scorer.encode_texts(captions).T)[0].numpy()
    order = [CLASSES[i] for i in np.argsort(-sims)]
    assert order[0] == name, f"{name}: ranked {order[:3]}"


def test_margin_score_prefers_the_named_shape(scorer):
    square, circle = _render(scorer, "square", "hull"), _render(scorer, "circle", "hull")
    scorer.set_prompt("a square")
    s = scorer.score(np.concatenate([square, circle]))
    assert s[0] > 0 > s[1]  # the square beats every rival; the circle does not
