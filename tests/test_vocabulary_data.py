"""The bundled model's training data: the judge's soft targets, morphs between shapes, scatters, lights."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[1] / "scripts"))

from shape_library import Library, ShapeClass  # noqa: E402
from vocabulary_data import Judge, VocabularyData, morph  # noqa: E402

from clipswarm_gcs.formation.judge import contour_ious  # noqa: E402
from clipswarm_gcs.formation.shapes import SHAPES, perimeter_points  # noqa: E402

NAMES = list(SHAPES)
K = len(NAMES)


GEOMETRIC = Library([ShapeClass(n, [n], [s.polygon], ["geometric"], s.convex) for n, s in SHAPES.items()], [])
"""The library of the project's own shapes only: the judge over 32 outlines instead of 1,500."""


@pytest.fixture(scope="module")
def judge() -> Judge:
    return Judge(GEOMETRIC)


def _formation(poly: np.ndarray, robots: int = 70) -> np.ndarray:
    return perimeter_points(poly, robots) * 30 + 50


def test_clean_square_is_a_square(judge):
    target = judge.soft_targets(judge.ious(_formation(SHAPES["square"].polygon)[None], "hull"))[0]
    assert NAMES[int(target.argmax())] == "square" and target.max() > 0.9
    assert target.shape == (K + 2,) and abs(target.sum() - 1) < 1e-5


def test_circle_and_octagon_share_a_drawing(judge):
    ious = np.zeros((1, K), np.float32)
    ious[0, NAMES.index("circle")], ious[0, NAMES.index("octagon")] = 0.95, 0.945
    target = judge.soft_targets(ious)[0]
    assert 0.3 < target[NAMES.index("octagon")] < target[NAMES.index("circle")] < 0.7


def test_a_shape_far_from_every_outline_is_a_blob(judge):
    ious = np.full((1, K), 0.5, np.float32)
    ious[0, 0] = 0.7
    assert judge.soft_targets(ious)[0, K + 1] > 0.95


def test_the_judge_labels_a_drawing_as_the_outline_it_was_drawn_from():
    data = VocabularyData(GEOMETRIC, 96, seed=0, negative_share=0.0, morph_share=0.0, lights_share=0.0)
    chunk = data.sample(48)
    clear = chunk.targets.max(1) > 0.5
    agree = chunk.targets.argmax(1)[clear] == chunk.meant[clear]
    assert clear.sum() >= 10 and agree.mean() >= 0.8, chunk.contour
    ious = Judge(GEOMETRIC).ious(chunk.formations, chunk.contour)
    assert (ious[np.arange(48), chunk.meant] >= 0.6).mean() >= 0.8  # mostly a good likeness of its own outline


def test_a_morph_hands_its_target_over_from_one_shape_to_the_other(judge):
    a, b = SHAPES["inverted triangle"].polygon, SHAPES["diamond"].polygon
    forms = np.stack([_formation(morph(a, b, t)) for t in np.linspace(0, 1, 6)])
    own = contour_ious(forms, "hull")[:, NAMES.index("diamond")]
    assert own[-1] > 0.95 and own[0] < 0.75
    assert np.all(np.diff(own) > 0), f"diamond IoU along the morph: {np.round(own, 3)}"
    diamond = judge.soft_targets(judge.ious(forms, "hull"))[:, NAMES.index("diamond")]
    assert diamond[0] < 0.05 < 0.9 < diamond[-1]


def test_chunks_carry_targets_for_every_drawing_and_scatters_stay_scatters():
    data = VocabularyData(GEOMETRIC, 96, seed=1, negative_share=0.6, lights_share=0.0)
    c = data.sample(64)
    assert c.images.shape == (64, 96, 96) and c.targets.shape == (64, K + 2) and c.drawing == "contour"
    assert np.allclose(c.targets.sum(1), 1, atol=1e-5)
    scattered = c.meant == K
    assert scattered.any() and np.all(c.targets[scattered, K] == 1)
    assert (c.images < 128).any(axis=(1, 2)).all()  # every drawing has ink


def test_lights_chunks_are_dots_with_a_glow_and_no_line():
    lights = VocabularyData(GEOMETRIC, 96, seed=2, negative_share=0.0, lights_share=1.0).sample(8)
    contour = VocabularyData(GEOMETRIC, 96, seed=2, negative_share=0.0, lights_share=0.0).sample(8)
    assert lights.drawing == "lights" and contour.drawing == "contour"
    grey = lambda im: ((im > 40) & (im < 215)).mean()  # noqa: E731  glow is mid grey; lines and dots are ink
    assert grey(lights.images) > 2 * grey(contour.images)
