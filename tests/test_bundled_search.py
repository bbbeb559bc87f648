"""Short searches with the bundled model draw the shape they are asked for: from uniform formations only, and
shown the lights alone."""

from __future__ import annotations

import numpy as np
import pytest

from clipswarm_gcs.formation.methods import race
from clipswarm_gcs.formation.params import SearchParams
from clipswarm_gcs.formation.scorers.bundled import load_bundled
from clipswarm_gcs.formation.search import search
from clipswarm_gcs.formation.shapes import PREDEFINED, SHAPES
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


@pytest.mark.parametrize("shape", PREDEFINED)
def test_a_search_shown_the_lights_alone_ends_on_the_shape_asked_for(shape):
    """The lights drawing (dots with a glow, no contour line), from the paper's warm start, which holds
    each of its five shapes as is, all robots on the outline: whichever of them is asked for, judged by
    the true shape's IoU, the search must end on it. A warm start holding the answer gives nothing away
    when it holds the four wrong ones too; from uniform formations alone the lights are not enough for
    a short search (10 robots, 10 iterations: a triangle's hull IoU fell from the start's best 0.86 to 0.72)."""
    scorer = load_bundled("fp32", "cpu")
    params = SearchParams.scaled(200, robots=40, iterations=3, warm_start="paper", drawing="lights", method="paper")
    found = search(f"a {shape}", scorer, params, seed=0)
    ious = contour_ious(found.positions[None], "hull")[0]
    asked = list(SHAPES).index(shape)
    print(f"lights drawing, {shape}: hull IoU {ious[asked]:.3f}, score {found.score:+.3f}")
    assert found.params["drawing"] == "lights" and len(found.history) == 3
    assert list(SHAPES)[ious.argmax()] == shape and ious[asked] >= CONVEX_BAR
