"""Algorithm 1: parameters, the population each step makes, and convergence on a scorer with a known optimum."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.formation.methods.paper import next_parts, onto_contour, selection_probabilities
from clipswarm_gcs.formation.params import SearchParams
from clipswarm_gcs.formation.render import Drawer, region_outline
from clipswarm_gcs.formation.scorers.iou import IouScorer
from clipswarm_gcs.formation.search import search, spread
from clipswarm_gcs.formation.start import (KNOWN_SHARE, WARM_SHARE, initial_population, random_formations, warm_kind,
                                           warm_start_formations)
from clipswarm_gcs.formation.shapes import PREDEFINED, SHAPES
from clipswarm_gcs.formation.judge import contour_ious
from clipswarm_gcs.formation.types import CANVAS

QUARTER = SearchParams(method="paper", robots=20, iterations=30, population=400, best=10, sampled=62, interior=5, random=58,
                       warm_start="none")
"""Table 1 at a quarter of its population (alter_best still makes 22 per best formation), from a random start."""


def shape_iou(formations: np.ndarray, shape: str, contour: str = "hull") -> np.ndarray:
    """IoU of each formation's drawn contour with a vocabulary outline (`contour_ious`'s column)."""
    return contour_ious(formations, contour)[:, list(SHAPES).index(shape)]


def test_defaults_are_table_1():
    p = SearchParams()
    assert (p.robots, p.lim, p.best, p.sampled, p.interior, p.random, p.population, p.iterations) == \
        (70, 2.0, 40, 250, 5, 230, 1600, 50)
    assert p.sizes() == {"best": 40, "altered": 880, "interior": 200, "sampled": 250, "random": 230}
    assert p.altered == 22 * p.best and sum(p.sizes().values()) == p.population


def test_scaled_keeps_table_1_proportions_and_explicit_values_win():
    p = SearchParams.scaled(400, iterations=3)
    assert (p.population, p.best, p.sampled, p.random, p.iterations) == (400, 10, 62, 58, 3)
    assert p.altered == 22 * p.best and sum(p.sizes().values()) == 400
    assert SearchParams.scaled(400, best=5).best == 5
    assert SearchParams.scaled() == SearchParams()


@pytest.mark.parametrize("bad, message", [
    (dict(robots=2), "robots must be at least 3"),
    (dict(population=700), "use a population of at least 760"),
    (dict(contour="star"), "contour must be one of hull, alpha"),
    (dict(lim=0), "lim must be positive"),
    (dict(iterations=0), "iterations must be at least 1"),
    (dict(sampled=-1), "must not be negative"),
])
def test_bad_parameters_are_user_errors(bad, message):
    with pytest.raises(UserError, match=message):
        SearchParams(**bad)


def test_first_population_is_uniform_plus_the_warm_start():
    rng = np.random.default_rng(0)
    pop = initial_population(rng, 1600, 70)
    assert pop.shape == (1600, 70, 2) and pop.min() >= 0 and pop.max() <= CANVAS
    count = round(WARM_SHARE * 1600)
    # each predefined formation comes first as is: its hull is that shape
    for i, name in enumerate(PREDEFINED):
        assert shape_iou(pop[i], name)[0] > 0.95, name
    warm = warm_start_formations(np.random.default_rng(0), 70, count)
    kinds = np.array([warm_kind(i) for i in range(count)])
    assert len(warm) == count and set(kinds) == {"as is", "dent", "keep", "turn"}
    # turned and stretched modifications reach shapes the five do not name, and are no longer upright squares
    turned = kinds == "turn"
    assert shape_iou(warm[turned], "diamond").max() > 0.9 > shape_iou(warm[~turned], "diamond").max()
    turned_squares = warm[turned & (np.arange(count) % len(PREDEFINED) == 0)]
    assert shape_iou(turned_squares, "square").max() < 0.95  # the as-is square is > 0.95 (above)
    # dented ones reach concave shapes: only they draw (alpha contour) anything close to a star
    dented = kinds == "dent"
    star = shape_iou(warm, "star", "alpha")
    assert star[dented].max() > 0.7 > star[~dented].max()
    # the rest is uniform over the canvas
    rest = pop[count:]
    assert abs(rest.mean() - CANVAS / 2) < 1 and rest.min() < 1 and rest.max() > CANVAS - 1


def test_the_papers_warm_start_keeps_the_five_shapes_and_none_is_uniform_only():
    count = round(WARM_SHARE * 1600)
    kinds = {warm_kind(i, "paper") for i in range(count)}
    assert kinds == {"as is", "keep"}  # plain random modifications: no turns, stretches or dents
    warm = initial_population(np.random.default_rng(0), 1600, 70, "paper")[:count]
    for i, name in enumerate(PREDEFINED):
        assert shape_iou(warm[i], name)[0] > 0.95, name
    # the extended warm start reaches a diamond (> 0.9) and a star (> 0.7); the paper's does not
    assert shape_iou(warm, "diamond").max() < 0.9 and shape_iou(warm, "star", "alpha").max() < 0.7
    np.testing.assert_array_equal(initial_population(np.random.default_rng(0), 1600, 70, "none"),
                                  random_formations(np.random.default_rng(0), 1600, 70))


def test_the_scorers_known_shapes_fill_half_the_extended_warm_start_as_is_and_upright():
    known = [SHAPES["heart"], SHAPES["star"], SHAPES["cross"]]
    count = round(WARM_SHARE * 1600)
    pop = initial_population(np.random.default_rng(0), 1600, 70, "extended", known)
    for i, shape in enumerate(known):  # each as is first: its drawing is that shape
        assert shape_iou(pop[i], shape.name, "alpha")[0] > 0.9, shape.name
    half = round(KNOWN_SHARE * count)
    heart = shape_iou(pop[:count], "heart", "alpha")
    assert heart[:half:3].min() > 0.6  # modified, but still the heart: no turns, stretches or dents
    for i, name in enumerate(PREDEFINED):  # then the predefined ones, as is first
        assert shape_iou(pop[half + i], name)[0] > 0.95, name
    # the paper's warm start and none ignore them
    for warm in ("paper", "none"):
        np.testing.assert_array_equal(initial_population(np.random.default_rng(0), 1600, 70, warm, known),
                                      initial_population(np.random.default_rng(0), 1600, 70, warm))


@pytest.mark.parametrize("contour", ["hull", "alpha"])
def test_each_step_makes_its_part_of_the_population(contour):
    params = SearchParams(contour=contour)
    rng = np.random.default_rng(1)
    pop = initial_population(rng, params.population, params.robots)
    scores = rng.uniform(0.2, 0.35, len(pop))
    drawer = Drawer(64, contour)
    on_contour = np.concatenate([drawer.draw(pop[i:i + 200]).on_contour for i in range(0, len(pop), 200)])
    top = np.argsort(-scores)[: params.best]
    parts = next_parts(rng, params, pop, scores, on_contour, top, drawer)

    assert list(parts) == ["best", "altered", "interior", "sampled", "random"]
    assert {k: len(v) for k, v in parts.items()} == params.sizes()
    assert sum(len(v) for v in parts.values()) == params.population
    for part in parts.values():
        assert part.shape[1:] == (70, 2) and part.min() >= 0 and part.max() <= CANVAS

    bf, bf_on = pop[top], on_contour[top]
    np.testing.assert_array_equal(parts["best"], bf)  # step 7
    altered = parts["altered"]  # step 8: first onto the contour, then one robot moved
    assert np.any(altered[: params.best] != bf)
    for j in range(params.best):
        moved = np.any(altered[j] != bf[j], axis=1)
        assert not moved[bf_on[j]].any()  # contour robots stay
        outlines = region_outline(drawer.to_pixels(bf[j]), drawer.size, contour)[1]
        for px in drawer.to_pixels(altered[j][moved]):
            gap = min(abs(cv2.pointPolygonTest(o.astype(np.float32) / 16, px.tolist(), True)) for o in outlines)
            assert gap < 0.05, "a robot moved onto the contour lies on the drawn outline"
    for j in range(params.best, params.altered):
        delta = altered[j] - bf[j % params.best]
        assert np.count_nonzero(np.any(delta != 0, axis=1)) <= 1 and np.abs(delta).max() <= params.lim
    interior = parts["interior"].reshape(params.best, params.interior, 70, 2)  # step 9
    delta = interior - bf[:, None]
    assert not np.any(delta[np.broadcast_to(bf_on[:, None], delta.shape[:3])])
    assert np.abs(delta).max() <= params.lim and np.any(delta != 0)


def test_sampling_is_proportional_to_score_shifted_only_for_negative_scores():
    p = selection_probabilities(np.array([0.20, 0.25, 0.30, 0.35]))
    assert p.sum() == pytest.approx(1) and np.all(np.diff(p) > 0)
    np.testing.assert_allclose(p, np.array([0.20, 0.25, 0.30, 0.35]) / 1.1)  # the paper: proportional to score
    q = selection_probabilities(np.array([-0.2, 0.0, 0.2]))  # margins below zero: shifted up by the lowest
    np.testing.assert_allclose(q, [0, 1 / 3, 2 / 3])
    np.testing.assert_allclose(selection_probabilities(np.full(3, 0.3)), 1 / 3)
    np.testing.assert_allclose(selection_probabilities(np.zeros(3)), 1 / 3)


def test_onto_contour_moves_interior_robots_onto_the_hull():
    drawer = Drawer(224, "hull")
    square = np.array([[10, 10], [90, 10], [90, 90], [10, 90]], float)
    inside = np.array([[50, 20], [80, 50], [45, 55]], float)
    pos = np.vstack([square, inside])
    on = np.array([True] * 4 + [False] * 3)
    moved = onto_contour(pos, on, drawer)
    np.testing.assert_array_equal(moved[:4], square)
    np.testing.assert_allclose(moved[4:], [[50, 10], [90, 50], [10, 55]], atol=0.3)


@pytest.mark.parametrize("shape", ["square", "triangle"])
def test_search_finds_the_known_optimum_from_a_random_start(shape):
    found = search(f"a {shape}", IouScorer(), QUARTER, seed=0)
    iou = shape_iou(found.positions[None], shape)[0]
    history = " ".join(f"{h:.3f}" for h in found.history[::5])
    print(f"\n{shape}: m=20, 30 iterations, n=400, random start: hull IoU {iou:.3f} "
          f"(scorer {found.score:.3f}); best every 5 iterations: {history}")
    assert iou >= 0.9
    assert found.history[-1] > found.history[0] and found.score == max(found.history)
    assert found.scorer == f"iou:{shape}" and found.positions.shape == (20, 2)


def _spacing(formations: np.ndarray) -> np.ndarray:
    """Closest pair of each formation over its span."""
    d = np.linalg.norm(formations[:, :, None] - formations[:, None], axis=-1)
    d[:, np.eye(formations.shape[1], dtype=bool)] = np.inf
    return d.min(axis=(1, 2)) / np.ptp(formations, axis=1).max(axis=1)


def test_spread_keeps_robots_apart_and_is_deterministic():
    rng = np.random.default_rng(3)
    formations = rng.uniform(0, CANVAS, (200, 8, 2))
    formations[:, 1] = formations[:, 0]  # coincident robots must separate too
    assert (_spacing(formations) == 0).all()
    again = formations.copy()
    spread(formations, 0.12)
    spread(again, 0.12)
    print(f"\nspread: smallest spacing after {_spacing(formations).min():.4f} (asked 0.12)")
    assert _spacing(formations).min() >= 0.12 * 0.999
    np.testing.assert_array_equal(formations, again)
    assert formations.min() >= 0 and formations.max() <= CANVAS


def _spread_batch() -> np.ndarray:
    rng = np.random.default_rng(11)
    formations = rng.uniform(0, CANVAS, (60, 30, 2))
    formations[::3, 1] = formations[::3, 0]  # coincident robots
    formations[1::3] = np.clip(formations[1::3] * 1.4 - 20, 0, CANVAS)  # robots along the canvas edges
    formations[2::6] = 50 + (formations[2::6] - 50) * 0.02  # a tight cluster
    return formations


@pytest.mark.parametrize("spacing, total, weighted, squares, moved", [
    (0.03, 177130.0484903906, 709540.6757046364, 11712711.0975063, 55),
    (0.12, 176981.69826546247, 709658.4941545861, 11663032.26665961, 60),
])
def test_spread_pushes_as_the_loop_over_formations_did(spacing, total, weighted, squares, moved):
    """Sums recorded from the k-d tree loop over formations that the batched sweep replaced (57e5bfb):
    the same pushes, tie directions, per-formation stopping and clipping, to rounding."""
    before = _spread_batch()
    after = spread(before.copy(), spacing)
    weights = np.arange(after.size).reshape(after.shape) % 7 + 1
    assert float(after.sum()) == pytest.approx(total, rel=1e-12)
    assert float((after * weights).sum()) == pytest.approx(weighted, rel=1e-12)
    assert float((after**2).sum()) == pytest.approx(squares, rel=1e-12)
    assert (after != before).any(axis=(1, 2)).sum() == moved
    untouched = ~(after != before).any(axis=(1, 2))
    assert (_spacing(before[untouched]) >= spacing).all()  # a formation with no close pair is left as it was


def test_search_with_spacing_returns_a_spaced_formation():
    params = replace(QUARTER, robots=8, iterations=4, spacing=0.12)
    found = search("a square", IouScorer(), params, seed=1)
    assert _spacing(found.positions[None])[0] >= 0.12 * 0.999
    assert found.params["spacing"] == 0.12


def test_same_seed_same_result_other_seed_other_result():
    params = replace(QUARTER, iterations=3, contour="alpha")
    a, b, c = (search("a star", IouScorer(), params, seed=s) for s in (7, 7, 8))
    np.testing.assert_array_equal(a.positions, b.positions)
    assert a.history == b.history
    assert not np.array_equal(a.positions, c.positions)
    assert a.params["contour"] == "alpha" and a.seed == 7


def test_empty_prompt_is_a_user_error():
    with pytest.raises(UserError, match="prompt is empty"):
        search("  ", IouScorer(), QUARTER)
