"""A short search with the bundled model on "a square" ends far closer to a square than it started."""

from __future__ import annotations

from clipswarm_gcs.formation.scorers.bundled import load_bundled
from clipswarm_gcs.formation.search import SearchParams, search
from clipswarm_gcs.formation.shapes import SHAPES
from clipswarm_gcs.formation.training_data import contour_ious

SQUARE = list(SHAPES).index("square")


def test_short_search_on_a_square_raises_its_hull_iou():
    scorer = load_bundled("fp32", "cpu")
    params = SearchParams(robots=16, iterations=4, population=96, best=4, sampled=12, interior=2, random=12,
                          warm_start=False)
    starts = []
    found = search("a square", scorer, params, seed=0, progress=lambda it: starts.append(it.best_positions))
    start = float(contour_ious(starts[0][None], "hull")[0, SQUARE])
    final = float(contour_ious(found.positions[None], "hull")[0, SQUARE])
    print(f"hull IoU with a square: random start's best {start:.3f} -> after search {final:.3f}")
    assert final >= start + 0.03 and final >= 0.8
