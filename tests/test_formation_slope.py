"""Score gradients: the scorer's by pixel (autograd), pulled back to the robots through the drawing's soft twin."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from clipswarm_gcs.formation import render
from clipswarm_gcs.formation.methods import race
from clipswarm_gcs.formation.params import SearchParams
from clipswarm_gcs.formation.render import Drawer
from clipswarm_gcs.formation.scorers import Differentiable
from clipswarm_gcs.formation.scorers.bundled import load_bundled
from clipswarm_gcs.formation.scorers.iou import IouScorer
from clipswarm_gcs.formation.search import search
from clipswarm_gcs.formation.slope import GRADIENT_COST, Slope, SoftDrawing
from clipswarm_gcs.formation.start import initial_population


@pytest.fixture(scope="module")
def scorer():
    found = load_bundled("fp32", "cpu")
    found.set_prompt("a diamond")
    return found


def _formations(n: int, seed: int = 0) -> np.ndarray:
    """Warm-start shapes, jittered: formations near an outline, as a search's lineages are."""
    rng = np.random.default_rng(seed)
    return np.clip(initial_population(rng, n, 40, "extended")[:n] + rng.normal(0, 1.5, (n, 40, 2)), 0, 100)


@pytest.mark.parametrize("size", [64, 224])
def test_the_twins_dots_lie_where_the_drawer_draws_them(size):
    """The twin reads the drawer's public geometry: each robot's soft dot (no outline given) is centred on
    its `to_pixels` position and holds about as much ink as the dot the drawer stamps there."""
    drawer = Drawer(size, "hull")
    robots = np.array([[20.0, 30.0], [75.5, 40.25], [50.0, 81.0]])
    twin = 255.0 - SoftDrawing(drawer).ink(torch.from_numpy(robots).float(), np.zeros((0, 2), np.intp),
                                           torch.arange(size * size)).detach().numpy().reshape(size, size)
    stamped = np.full((1, size, size), 255, np.uint8)
    render.DotStamp(max(1, round(size / 90))).stamp(stamped, drawer.to_pixels(robots)[None])
    drawn = 255.0 - stamped[0]
    rows, cols = np.mgrid[:size, :size]
    for col, row in drawer.to_pixels(robots):
        near = (np.abs(cols - col) < 5) & (np.abs(rows - row) < 5)
        ink = np.where(near, twin, 0.0)
        centre = ((cols * ink).sum() / ink.sum(), (rows * ink).sum() / ink.sum())
        np.testing.assert_allclose(centre, (col, row), atol=0.2)
        assert abs(ink.sum() / (drawn * near).sum() - 1) < 0.25


def test_only_the_clip_scorers_are_differentiable(scorer):
    assert isinstance(scorer, Differentiable) and not isinstance(IouScorer(), Differentiable)


def test_the_pixel_gradient_predicts_what_a_step_along_it_does_to_the_score(scorer):
    """Every pixel one gray level (the drawing's smallest step) along its gradient's sign: the score moves by
    what the gradient says (within a fifth), and the other way round it falls."""
    drawings = Drawer(scorer.image_size, "hull").draw(_formations(4)).images.copy()
    grad = scorer.pixel_gradient(drawings)
    assert grad.shape == drawings.shape and grad.dtype == np.float32
    before = scorer.score(drawings)
    up = np.clip(drawings + np.sign(grad), 0, 255).astype(np.uint8)
    down = np.clip(drawings - np.sign(grad), 0, 255).astype(np.uint8)
    predicted = (grad * (up.astype(float) - drawings)).sum(axis=(1, 2))
    assert np.allclose(scorer.score(up) - before, predicted, rtol=0.2)
    assert (scorer.score(down) < before).all()


def _central_differences(scorer, drawer: Drawer, x: np.ndarray, delta: float = 0.5) -> np.ndarray:
    m = len(x)
    moved = np.repeat(x[None], 2 * m, 0)
    moved[np.arange(2 * m), np.arange(2 * m) // 2, np.arange(2 * m) % 2] += delta
    back = np.repeat(x[None], 2 * m, 0)
    back[np.arange(2 * m), np.arange(2 * m) // 2, np.arange(2 * m) % 2] -= delta
    up = scorer.score(drawer.draw(moved).images.copy())
    down = scorer.score(drawer.draw(back).images.copy())
    return ((up - down) / (2 * delta)).reshape(m, 2)


@pytest.mark.parametrize("contour, drawing, agree", [("hull", "contour", 0.6), ("alpha", "contour", 0.25),
                                                     ("hull", "lights", 0.7)])
def test_the_slope_points_where_the_real_drawings_scores_rise(scorer, contour, drawing, agree):
    """Against central differences through the real drawer and scorer (2m drawings a gradient); the alpha
    shape's twin draws its outline along the robots, the drawing along the filled region's pixels, so it
    agrees less."""
    slope = Slope(scorer, contour, drawing)
    slope.limit = 10 * GRADIENT_COST
    formations = _formations(3)
    gradients = slope(formations)
    drawer = Drawer(scorer.image_size, contour, drawing=drawing)
    for x, g in zip(formations, gradients):
        truth = _central_differences(scorer, drawer, x)
        cos = (g * truth).sum() / np.linalg.norm(g) / np.linalg.norm(truth)
        assert cos > agree, f"cos {cos:.2f}"


def test_a_slope_counts_its_gradients_and_refuses_what_its_limit_cannot_pay(scorer):
    slope = Slope(scorer, "hull", "contour")
    slope.limit = 4 * GRADIENT_COST
    assert slope(_formations(3)).shape == (3, 40, 2)
    assert slope(_formations(2)) is None
    assert slope.take() == 3 * GRADIENT_COST and slope.take() == 0 and slope.limit == GRADIENT_COST


def test_a_race_follows_the_gradient_and_adapts_each_lineages_reach(scorer):
    params = SearchParams(method="race", robots=40)
    method, rng = race.Race(), np.random.default_rng(0)
    slope = Slope(scorer, "hull", "contour")
    slope.limit = 10**6
    first = method.first_population(rng, params)
    drawer = Drawer(scorer.image_size, "hull")
    population = method.next_population(rng, params, first, scorer.score(drawer.draw(first).images.copy()),
                                        np.zeros(first.shape[:2], bool), drawer, slope)
    steps = len(race.GRADIENT_STEPS)
    assert len(population) == race.BROOD + steps * race.LINEAGES
    assert slope.take() == GRADIENT_COST * race.LINEAGES
    gradient_children = population[race.BROOD:].reshape(race.LINEAGES, steps, 40, 2)
    largest = np.abs(gradient_children - method.best[:, None]).max(axis=(2, 3))
    inside = ((gradient_children > 0) & (gradient_children < 100)).all(axis=(1, 2, 3))  # the canvas clips moves
    assert inside.sum() >= race.LINEAGES - 2
    assert np.allclose(largest[inside], race.REACH * np.array(race.GRADIENT_STEPS), atol=1e-9)
    assert (largest <= race.REACH * np.array(race.GRADIENT_STEPS) + 1e-9).all()
    # lineage 0's largest gradient step wins; every other child loses to its parent
    scores = np.full(len(population), -1.0)
    scores[race.BROOD + steps - 1] = method.best_scores[0] + 1
    method.next_population(rng, params, population, scores, np.zeros(population.shape[:2], bool), drawer, slope)
    assert method.reach[0] == pytest.approx(race.REACH * race.GRADIENT_STEPS[-1])
    assert np.allclose(method.reach[1:], race.REACH / 2)


def test_a_race_runs_a_second_race_then_climbs_on_the_better_ones_lineage():
    params = SearchParams(method="race", robots=12)
    method, rng, drawer = race.Race(), np.random.default_rng(0), Drawer(64)
    scorer = IouScorer()
    scorer.set_prompt("a square")
    population, sizes = method.first_population(rng, params), []
    while len(method.finals) < race.RACES:
        scores = scorer.score(drawer.draw(population).images.copy())
        population = method.next_population(rng, params, population, scores, np.zeros(population.shape[:2], bool),
                                            drawer, None)
        sizes.append(len(population))
    second = sizes.index(race.FIRST)  # the population after the first EPOCH evaluations is a fresh first one
    assert race.FIRST + race.BROOD * second >= race.EPOCH > race.FIRST + race.BROOD * (second - 1)
    assert sizes.count(race.FIRST) == 1 and sizes[-1] == race.BROOD  # the third climbs on, from no new start
    (first_best, first_score, _), (second_best, second_score, _) = method.finals
    assert len(method.best) == 1 and method.best_scores[0] == max(first_score, second_score)
    assert np.array_equal(method.best[0], first_best if first_score >= second_score else second_best)


def test_a_search_counts_its_gradients_in_the_budget_and_spends_it_exactly(scorer):
    budget = race.FIRST + 500
    found = search("a diamond", scorer, SearchParams(method="race", robots=20, budget=budget), seed=0)
    scored = race.FIRST + race.BROOD * (len(found.history) - 1)
    assert found.params["evaluations"] == budget and scored < budget  # gradients paid for the rest
