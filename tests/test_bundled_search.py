"""A short search with the bundled model on "a square" ends far closer to a square than it started."""

from __future__ import annotations

import numpy as np

from clipswarm_gcs.formation.scorers.bundled import load_bundled
from clipswarm_gcs.formation.search import SearchParams, random_formations, search
from clipswarm_gcs.formation.shapes import SHAPES
from clipswarm_gcs.formation.training_data import contour_ious

SQUARE = list(SHAPES).index("square")


def test_short_search_on_a_square_raises_its_hull_iou():
    scorer = load_bundled("fp32", "cpu")
    params = SearchParams(robots=16, iterations=5, population=96, best=4, sampled=12, interior=2, random=12,
                          warm_start=False)
    # without a warm start the first population is exactly these uniform formations
    start = random_formations(np.random.default_rng(0), params.population, params.robots)
    start_iou = float(contour_ious(start, "hull")[:, SQUARE].mean())
    found = search("a square", scorer, params, seed=0)
    final = float(contour_ious(found.positions[None], "hull")[0, SQUARE])
    print(f"hull IoU with a square: random start {start_iou:.3f} (mean of the first population) "
          f"-> after search {final:.3f}")
    assert final >= start_iou + 0.05
