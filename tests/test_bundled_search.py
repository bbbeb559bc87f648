"""A short search with the bundled model, from uniform formations only, draws the triangle it is asked for."""

from __future__ import annotations

import numpy as np
import pytest

from clipswarm_gcs.formation.methods import race
from clipswarm_gcs.formation.params import SearchParams
from clipswarm_gcs.formation.scorers.bundled import load_bundled
from clipswarm_gcs.formation.search import search
from clipswarm_gcs.formation.shapes import SHAPES
from clipswarm_gcs.formation.start import random_formations
from clipswarm_gcs.formation.judge import contour_ious

TRIANGLE = list(SHAPES).index("triangle")
CONVEX_BAR = 0.88
"""scripts/eval_formations.py's bar for a convex shape: the true shape first with at least this hull IoU."""


@pytest.mark.parametrize("params, first, margin", [
    (SearchParams.scaled(200, robots=10, iterations=10, warm_start="none", method="paper"), 200, 0.05),
    (SearchParams(method="race", robots=10, warm_start="none", budget=race.FIRST + 800), race.FIRST, 0.02),
], ids=["paper", "race"])
def test_short_search_from_a_random_start_draws_a_triangle(params, first, margin):
    """Judged by the true shape's IoU, not by the scorer: the search must reach a triangle (first of the 32
    shapes, over the convex bar) and end beyond the best its start held (by less for race: the best of its
    800 uniform formations is already a triangle at 0.884). A triangle, because random scatters' hulls are
    already square-like (a square's IoU tops 0.9 among them)."""
    scorer = load_bundled("fp32", "cpu")
    # without a warm start the first population is exactly these uniform formations
    start = contour_ious(random_formations(np.random.default_rng(0), first, params.robots), "hull")
    found = search("a triangle", scorer, params, seed=0)
    ious = contour_ious(found.positions[None], "hull")[0]
    print(f"hull IoU with a triangle: best of the random start {start[:, TRIANGLE].max():.3f} -> after the "
          f"search {ious[TRIANGLE]:.3f} (rank {int((ious > ious[TRIANGLE]).sum()) + 1} of {len(SHAPES)})")
    assert ious.argmax() == TRIANGLE and ious[TRIANGLE] >= CONVEX_BAR
    assert ious[TRIANGLE] >= start[:, TRIANGLE].max() + margin


def test_a_search_shown_the_lights_alone_still_finds_the_shape():
    """The lights drawing (dots with a glow, no contour line), with a warm start whose as-is triangle is all
    robots on the outline: judged by the true shape's IoU, the search must end on a triangle."""
    scorer = load_bundled("fp32", "cpu")
    params = SearchParams.scaled(200, robots=40, iterations=3, warm_start="paper", drawing="lights", method="paper")
    found = search("a triangle", scorer, params, seed=0)
    ious = contour_ious(found.positions[None], "hull")[0]
    print(f"lights drawing: hull IoU with a triangle {ious[TRIANGLE]:.3f}, score {found.score:+.3f}")
    assert found.params["drawing"] == "lights" and len(found.history) == 3
    assert ious.argmax() == TRIANGLE and ious[TRIANGLE] >= CONVEX_BAR
