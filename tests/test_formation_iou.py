"""The IoU test scorer: its optimum is the target shape, wherever and however big it is drawn."""

from __future__ import annotations

import numpy as np
import pytest

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.formation.render import Drawer
from clipswarm_gcs.formation.scorers.iou import IouScorer, target_shape
from clipswarm_gcs.formation.shapes import SHAPES, sample_formation


def _drawn(shape: str, contour: str = "hull", scale: float = 25.0, centre=(50.0, 50.0), seed: int = 0) -> np.ndarray:
    pts = sample_formation(SHAPES[shape], 60, np.random.default_rng(seed)) * scale + centre
    return Drawer(128, contour).draw(pts[None]).images.copy()


@pytest.mark.parametrize("prompt, shape", [
    ("a square", "square"), ("An inverted triangle!", "inverted triangle"), ("the shape of a triangle", "triangle"),
    ("a five-pointed star", "star"), ("a Stop Sign", "octagon"),
])
def test_the_prompt_names_the_target(prompt, shape):
    assert target_shape(prompt).name == shape


def test_a_prompt_without_a_known_shape_is_a_user_error():
    with pytest.raises(UserError, match="names none"):
        IouScorer().set_prompt("a nice swarm")


def test_the_target_shape_scores_near_one_anywhere_and_any_size():
    scorer = IouScorer()
    scorer.set_prompt("a triangle")
    assert scorer.id == "iou:triangle"
    placed = [_drawn("triangle"), _drawn("triangle", scale=18, centre=(30, 65)), _drawn("triangle", scale=35),
              _drawn("triangle", centre=(60, 40), seed=1)]
    scores = scorer.score(np.concatenate(placed))
    print("triangle drawn at four places and sizes:", np.round(scores, 3))
    # pixels, robots cutting corners and the dots' anti-aliased fringe (ink to the scorer) keep it below 1
    assert scores.min() > 0.88 and np.ptp(scores) < 0.08


def test_other_shapes_and_random_scatters_score_lower():
    scorer = IouScorer(SHAPES["triangle"])
    scorer.set_prompt("a square")  # a given target stays
    rng = np.random.default_rng(1)
    others = np.concatenate([_drawn("square"), _drawn("inverted triangle"), _drawn("circle"),
                             Drawer(128).draw(rng.uniform(0, 100, (1, 60, 2))).images])
    target = scorer.score(_drawn("triangle"))[0]
    scores = scorer.score(others)
    print(f"triangle {target:.3f}; square, inverted triangle, circle, scatter: {np.round(scores, 3)}")
    assert (scores < target - 0.1).all()


def test_concave_target_with_alpha_contour():
    scorer = IouScorer(SHAPES["star"])
    star, square = scorer.score(np.concatenate([_drawn("star", "alpha"), _drawn("square", "alpha")]))
    assert star > 0.8 and star > square + 0.15
