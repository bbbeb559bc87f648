"""The bundled scorer ranks the right caption first for fixed, clean renders of several shapes."""

from __future__ import annotations

import numpy as np
import pytest

from clipswarm_gcs.formation.render import Drawer
from clipswarm_gcs.formation.scorers.bundled import load_bundled
from clipswarm_gcs.formation.shapes import SHAPES, perimeter_points, place

CASES = [("square", "hull"), ("triangle", "hull"), ("inverted triangle", "hull"), ("hexagon", "hull"),
         ("diamond", "hull"), ("drop", "hull"), ("rectangle", "hull"), ("letter L", "alpha"), ("star", "alpha"),
         ("house", "alpha"), ("cross", "alpha"), ("heart", "alpha")]


TOP_OF_ALL = 10
"""Near-twins among the library's shapes (a rounded square, a stop sign) may rank above a clean drawing."""


@pytest.fixture(scope="module")
def scorer():
    return load_bundled("fp32", "cpu")


def _render(scorer, name: str, contour: str) -> np.ndarray:
    pts = place(perimeter_points(SHAPES[name].polygon, 70), 70.0, np.full(2, 50.0))
    return Drawer(scorer.image_size, contour).draw(pts[None]).images.copy()


@pytest.mark.parametrize("name,contour", CASES)
def test_right_caption_ranks_first_among_the_geometric_shapes_and_near_the_top_of_all(scorer, name, contour):
    names = scorer.vocabulary.names
    sims = (scorer.encode_images(_render(scorer, name, contour)) @ scorer.encode_texts([f"a {c}" for c in names]).T)[0]
    order = [names[i] for i in np.argsort(-sims.numpy())]
    geometric = [c for c in order if c in SHAPES]
    assert geometric[0] == name, f"{name}: ranked {geometric[:3]} among the geometric shapes"
    assert order.index(name) < TOP_OF_ALL, f"{name}: ranked {order.index(name) + 1} of {len(names)}: {order[:5]}"


def test_margin_score_prefers_the_named_shape(scorer):
    square, circle = _render(scorer, "square", "hull"), _render(scorer, "circle", "hull")
    scorer.set_prompt("a square")
    s = scorer.score(np.concatenate([square, circle]))
    assert s[0] > 0 > s[1]  # the square beats every rival; the circle does not
