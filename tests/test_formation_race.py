"""`--method race`: the budget, the halving of the lineages, the merged moves, and that it climbs."""

from __future__ import annotations

import numpy as np
import pytest

from clipswarm_gcs.formation.methods import race
from clipswarm_gcs.formation.params import SearchParams
from clipswarm_gcs.formation.render import Drawer
from clipswarm_gcs.formation.scorers.iou import IouScorer
from clipswarm_gcs.formation.search import search
from clipswarm_gcs.formation.types import CANVAS

PARAMS = SearchParams(method="race", robots=12, warm_start="none")


def test_the_budget_is_spent_exactly_and_a_larger_one_continues_the_same_search():
    short = search("a square", IouScorer(), SearchParams(method="race", robots=12, budget=race.FIRST + 300), seed=4)
    longer = search("a square", IouScorer(), SearchParams(method="race", robots=12, budget=race.FIRST + 600), seed=4)
    assert short.params["evaluations"] == short.params["budget"] == race.FIRST + 300
    # the first population, then broods of 128 until the budget, the last one cut to what is left
    assert len(short.history) == 1 + 3 and len(longer.history) == 1 + 5
    assert longer.history[:3] == short.history[:3]
    again = search("a square", IouScorer(), SearchParams(method="race", robots=12, budget=race.FIRST + 300), seed=4)
    np.testing.assert_array_equal(again.positions, short.positions)


def test_the_default_budget_is_a_tenth_of_the_papers():
    assert race.Race().budget(SearchParams()) == 8_000 == SearchParams().population * SearchParams().iterations // 10


def test_a_search_climbs_from_its_first_population():
    found = search("a square", IouScorer(), SearchParams(method="race", robots=12, warm_start="none", budget=3_000), seed=1)
    # the IoU scorer's best is 1: the search closes more than half the first population's gap to it
    assert found.score == max(found.history) and 1 - found.score < 0.5 * (1 - found.history[0])


def test_lineages_never_get_worse_and_halve_every_round_down_to_one():
    rng = np.random.default_rng(0)
    method, drawer = race.Race(), Drawer(64)
    scorer = IouScorer()
    scorer.set_prompt("a square")
    population = method.first_population(rng, PARAMS)
    alive, best = [], []
    for _ in range(5 * race.ROUND):
        scores = scorer.score(drawer.draw(population).images.copy())
        population = method.next_population(rng, PARAMS, population, scores, np.zeros(population.shape[:2], bool),
                                            drawer, None)
        alive.append(len(method.best))
        best.append(method.best_scores.max())
        assert population.shape == (race.BROOD, 12, 2) and (population >= 0).all() and (population <= CANVAS).all()
    assert alive[0] == race.LINEAGES == 16 and alive[race.ROUND - 1] == 16
    assert [alive[k * race.ROUND] for k in range(1, 5)] == [8, 4, 2, 1] and alive[-1] == 1
    assert all(b >= a for a, b in zip(best, best[1:]))


def test_merge_adds_up_the_best_moves_at_each_count():
    moves = np.random.default_rng(0).normal(size=(20, 4, 2))
    sums = race.merge(moves)
    # the sums after 2, 4, 8, 16 (MERGES) and all 20 moves: the largest three
    assert len(sums) == race.MERGED == 3
    for total, count in zip(sums, (8, 16, 20)):
        np.testing.assert_allclose(total, moves[:count].sum(axis=0))
    np.testing.assert_allclose(race.merge(moves[:3])[-1], moves[:3].sum(axis=0))  # 2, then all 3
    assert len(race.merge(moves[:3])) == 2
    assert race.merge(moves[:1]) == []  # one move alone is already scored


@pytest.mark.parametrize("spacing", [0.0, 0.1])
def test_children_keep_the_spacing(spacing):
    params = SearchParams(method="race", robots=12, warm_start="none", spacing=spacing, budget=race.FIRST + 256)
    found = search("a square", IouScorer(), params, seed=2)
    if spacing:
        gaps = np.linalg.norm(found.positions[:, None] - found.positions[None], axis=-1)
        gaps[np.diag_indices(12)] = np.inf
        assert gaps.min() >= 0.99 * spacing * np.ptp(found.positions, axis=0).max()


def test_a_warp_moves_near_robots_together_and_leaves_far_ones():
    # two clusters at least 90 units apart: a warp centred in one (radius at most 30) barely moves the other
    rng = np.random.default_rng(3)
    cluster = rng.uniform(0, 5, (6, 2))
    formations = np.repeat(np.concatenate([cluster, cluster + 95])[None], 200, axis=0)
    reach = rng.uniform(0.5, 4, 200)
    moves = race.warp(rng, formations, reach)
    size = np.linalg.norm(moves, axis=-1)
    centre = size.argmax(axis=1)
    for move, top, r in zip(moves, centre, reach):
        assert (np.abs(move[top]) <= r).all()
        # one direction for all: every move is parallel to the largest one
        assert np.allclose(move[:, 0] * move[top, 1] - move[:, 1] * move[top, 0], 0, atol=1e-12)
    share = size / size.max(axis=1, keepdims=True)
    near = (np.arange(12) < 6) == (centre[:, None] < 6)
    assert (share[~near] <= np.exp(-90**2 / (2 * race.WARP_RADII[1] ** 2))).all()
    assert np.median(share[near]) > 0.9


def test_an_affine_child_keeps_straight_lines_and_moves_its_edge_by_about_a_step():
    """An affine move maps the formation as a whole: collinear robots stay collinear, the centroid moves by at
    most half a step per coordinate, and a robot at the rms radius moves by no more than about two steps."""
    rng = np.random.default_rng(5)
    line = np.linspace(0, 1, 10)[:, None] * [40.0, 20.0] + 30.0
    formations = np.repeat(np.concatenate([line, rng.uniform(20, 80, (10, 2))])[None], 300, axis=0)
    step = rng.uniform(0.5, 3.0, 300)
    moved = formations + race.affine(rng, formations, step)
    a, b = moved[:, 1] - moved[:, 0], moved[:, :10] - moved[:, :1]
    assert np.allclose(a[:, None, 0] * b[..., 1] - a[:, None, 1] * b[..., 0], 0, atol=1e-9)
    centroid = moved.mean(1) - formations.mean(1)
    assert (np.abs(centroid) <= 0.5 * step[:, None] + 1e-9).all()
    spread = np.sqrt(((moved - moved.mean(1, keepdims=True) - (formations - formations.mean(1, keepdims=True))) ** 2)
                     .sum(-1).mean(1))
    assert (spread <= 2 * step + 1e-9).all() and np.median(spread / step) > 0.3
