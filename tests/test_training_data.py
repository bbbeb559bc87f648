"""The bundled model's data: the judge's soft targets and hard labels, and morphs between shapes."""

from __future__ import annotations

import numpy as np

from clipswarm_gcs.formation.shapes import SHAPES, perimeter_points
from clipswarm_gcs.formation.training_data import (BLOB, CLASSES, SCATTER, FormationData, contour_ious, hard_labels,
                                                   morph, shape_top1, soft_targets)

NAMES = list(SHAPES)


def _formation(poly: np.ndarray, robots: int = 70) -> np.ndarray:
    return perimeter_points(poly, robots) * 30 + 50


def test_clean_square_is_a_square_both_softly_and_hard():
    ious = contour_ious(_formation(SHAPES["square"].polygon)[None], "hull")
    target = soft_targets(ious)[0]
    assert CLASSES[int(target.argmax())] == "square" and target.max() > 0.9
    assert abs(target.sum() - 1) < 1e-5
    assert CLASSES[int(hard_labels(ious)[0])] == "square"


def test_circle_and_octagon_share_a_drawing_and_the_hard_label_abstains_when_close():
    ious = np.zeros((1, len(SHAPES)))
    ious[0, NAMES.index("circle")], ious[0, NAMES.index("octagon")] = 0.95, 0.945
    target = soft_targets(ious)[0]
    assert 0.3 < target[CLASSES.index("octagon")] < target[CLASSES.index("circle")] < 0.7
    assert hard_labels(ious)[0] == -1


def test_a_shape_far_from_every_outline_is_a_blob():
    ious = np.full((1, len(SHAPES)), 0.5)
    ious[0, 0] = 0.7
    assert soft_targets(ious)[0, CLASSES.index(BLOB)] > 0.95
    assert CLASSES[int(hard_labels(ious)[0])] == BLOB


def test_a_morph_hands_its_target_over_from_one_shape_to_the_other():
    a, b = SHAPES["inverted triangle"].polygon, SHAPES["diamond"].polygon
    forms = np.stack([_formation(morph(a, b, t)) for t in np.linspace(0, 1, 6)])
    own = contour_ious(forms, "hull")[:, NAMES.index("diamond")]
    assert own[-1] > 0.95 and own[0] < 0.75
    assert np.all(np.diff(own) > 0), f"diamond IoU along the morph: {np.round(own, 3)}"
    diamond = soft_targets(contour_ious(forms, "hull"))[:, CLASSES.index("diamond")]
    assert diamond[0] < 0.05 < 0.9 < diamond[-1]


def test_samples_carry_targets_for_every_drawing_and_scatters_stay_scatters():
    s = FormationData(96, seed=1).sample(64, robots=40, contour="hull")
    assert s.images.shape == (64, 96, 96) and s.targets.shape == (64, len(CLASSES))
    assert np.allclose(s.targets.sum(1), 1, atol=1e-5)
    scatter = s.labels == CLASSES.index(SCATTER)
    assert scatter.any() and np.all(s.targets[scatter, CLASSES.index(SCATTER)] == 1)


def test_shape_top1_counts_only_drawings_of_shapes():
    k = len(SHAPES)
    text = np.eye(k + 2)[:k]  # one caption per shape
    labels = np.array([0, 1, 2, -1, k, k + 1])  # three shapes, one dropped, a scatter, a blob
    images = np.eye(k + 2)[[0, 2, 2, 3, 0, 0]]  # right, wrong, right; the rest must not count
    assert shape_top1(images, text, labels) == 2 / 3
