"""Lights on the outline: re-placing a found formation's robots along its contour, the metrics, keep or revert."""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np
import pytest

from clipswarm_gcs.formation.evaluate import Evaluator
from clipswarm_gcs.formation.layout import (EVEN_STRETCH, formation_outline, largest_dark_stretch,
                                            on_outline_share, outline_layout, search_spacing, shape_distance,
                                            shape_region, true_shape_iou)
from clipswarm_gcs.formation.polish import (BUDGET, KEEP_TOLERANCE, SHAPE_DRIFT, SHIFTS, choose_layout, polish_layout,
                                            steady_score)
from clipswarm_gcs.formation.render import Drawer, region_outline
from clipswarm_gcs.formation.scorers.iou import IouScorer
from clipswarm_gcs.formation.shapes import SHAPES, interior_points, perimeter_points, place
from clipswarm_gcs.formation.judge import contour_ious
from clipswarm_gcs.formation.types import CANVAS, Formation

CENTRE = np.full(2, CANVAS / 2)


def found(shape: str, edge: int, inside: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A formation as a search leaves it: every vertex of `shape`, `edge` robots at uneven places on its
    outline, `inside` robots within it; 70 canvas units across. Returns (positions, the shape's vertices)."""
    rng = np.random.default_rng(seed)
    poly = SHAPES[shape].polygon
    outline = perimeter_points(poly, 1000)
    pts = np.vstack([poly, outline[np.sort(rng.choice(1000, edge, replace=False))],
                     interior_points(0.6 * poly, inside, rng)])
    positions = place(pts, 0.7 * CANVAS, CENTRE)
    return positions, positions[:len(poly)]


def region_iou(a: np.ndarray, b: np.ndarray, contour: str) -> float:
    """IoU of two formations' contour regions, where they stand (not normalised), at 512 px."""
    drawer = Drawer(512, contour)
    ma, mb = (region_outline(drawer.to_pixels(p), 512, contour)[0].astype(bool) for p in (a, b))
    return float((ma & mb).sum() / max((ma | mb).sum(), 1))


def pairwise(points: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(points[:, None] - points[None], axis=-1)
    return d[np.triu_indices(len(points), 1)]


def test_metrics_of_known_formations():
    square = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], float)
    lights = np.vstack([square, [[5, 0]]])  # 5 lights on 40 units: even spacing 8, largest gap 10
    assert largest_dark_stretch(lights, square) == pytest.approx(10 / 8)
    assert on_outline_share(np.vstack([lights, [[5, 5]]]), square) == pytest.approx(5 / 6)
    assert largest_dark_stretch(np.array([[5, 5]]), square) == np.inf
    even = place(perimeter_points(SHAPES["diamond"].polygon, 8), 0.7 * CANVAS, CENTRE)
    outline = formation_outline(even, "hull")
    assert on_outline_share(even, outline) == 1.0
    assert largest_dark_stretch(even, outline) == pytest.approx(1.0, abs=0.01)
    assert true_shape_iou(even, "diamond") > 0.9


def test_the_true_shape_iou_reads_one_polygon_alike_whatever_robots_it_passes_through():
    """One hull with 20 more robots on its edges, 12 times: the judge's own grid reads it 0.007-0.015 apart
    (range), `true_shape_iou` (4x finer) 0.002-0.005, so lights re-laid on an outline compare on shape."""
    rng = np.random.default_rng(3)
    hull = place(SHAPES["triangle"].polygon @ np.array([[1.0, 0.1], [-0.1, 1.0]]) * [1.0, 0.9], 0.7 * CANVAS, CENTRE)
    coarse, fine = [], []
    for _ in range(12):
        i, t = rng.integers(3, size=20), rng.uniform(0.05, 0.95, (20, 1))
        lit = np.vstack([hull, hull[i] + t * (np.roll(hull, -1, 0)[i] - hull[i])])
        coarse.append(contour_ious(lit[None], "hull")[0, list(SHAPES).index("triangle")])
        fine.append(true_shape_iou(lit, "triangle"))
    assert np.ptp(fine) < 0.006
    assert np.ptp(fine) < np.ptp(coarse) / 2
    assert abs(np.mean(fine) - true_shape_iou(hull, "triangle")) < 0.003


def test_shape_distance_ignores_size_and_place_and_sees_proportions():
    square = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], float)
    assert shape_distance(shape_region([square]), shape_region([square * 3.7 + [20, 5]])) < 0.002
    flat = square * [1.118, 0.8944]  # the same area, a fifth flatter: IoU 0.894 / 1.106 with the square
    assert shape_distance(shape_region([square]), shape_region([flat])) == pytest.approx(1 - 0.8944 / 1.1056,
                                                                                        abs=0.005)


def test_robots_inside_move_onto_the_outline_evenly_corners_kept_shape_unchanged():
    positions, corners = found("diamond", edge=10, inside=6)
    before = formation_outline(positions, "hull")
    assert on_outline_share(positions, before) < 0.75 and largest_dark_stretch(positions, before) > 2

    laid = outline_layout(positions, "hull")

    assert laid.shape == positions.shape
    assert on_outline_share(laid, before) == 1.0
    assert largest_dark_stretch(laid, before) <= 1.3
    assert largest_dark_stretch(laid, formation_outline(laid, "hull")) <= 1.3
    assert np.linalg.norm(laid[None] - corners[:, None], axis=-1).min(axis=1).max() < 0.05
    assert region_iou(positions, laid, "hull") >= 0.97
    np.testing.assert_array_equal(outline_layout(positions, "hull"), laid)


def test_robots_beyond_what_the_outline_holds_fill_the_inside_at_the_spacing():
    positions, corners = found("diamond", edge=40, inside=16)
    spacing = 4.0  # the diamond's outline (161 units) holds 40 robots at 4 units; 60 are there
    before = formation_outline(positions, "hull")

    laid = outline_layout(positions, "hull", spacing)

    assert pairwise(laid).min() >= spacing * (1 - 1e-9)
    lights = on_outline_share(laid, before) * len(laid)
    assert 30 <= lights <= 40
    assert largest_dark_stretch(laid, before) <= 1.3
    assert np.linalg.norm(laid[None] - corners[:, None], axis=-1).min(axis=1).max() < 0.05
    assert region_iou(positions, laid, "hull") >= 0.97  # the extra robots are inside, none outside


def test_few_robots_light_a_bent_outline_evenly_its_weakest_corner_giving_up_its_robot():
    """8 robots, a diamond's hull bent a third of the way along one edge (as a weak search leaves it): a robot
    on each of the five corners would leave a stretch 1.33x the even spacing; four corners, two robots an edge,
    are even, so the bend gives up its robot."""
    poly = place(SHAPES["diamond"].polygon, 0.7 * CANVAS, CENTRE)
    a, b = poly[0], poly[1]
    normal = np.array([(b - a)[1], -(b - a)[0]])  # outward: the polygon runs anticlockwise
    bend = a + (b - a) / 3 + 0.15 * normal
    positions = np.vstack([poly, bend, CENTRE + [[-3, 0], [3, 0], [0, 5]]])
    outline = formation_outline(positions, "hull")
    assert len(outline[0]) == 5

    laid = outline_layout(positions, "hull", spacing=5.0)

    own = formation_outline(laid, "hull")
    assert on_outline_share(laid, own) == 1.0
    assert largest_dark_stretch(laid, own) <= 1.3
    assert np.linalg.norm(laid[None] - poly[:, None], axis=-1).min(axis=1).max() < 0.05


def test_alpha_outline_of_a_star_keeps_its_tips_and_the_lights_draw_their_own_outline_evenly():
    positions, corners = found("star", edge=50, inside=6)
    before = formation_outline(positions, "alpha")  # its notches rounded, as an alpha shape of 56 robots draws them

    laid = outline_layout(positions, "alpha")

    own = formation_outline(laid, "alpha")  # what the lights draw: the notches a little blunter than before
    assert on_outline_share(laid, own) == 1.0
    assert largest_dark_stretch(laid, own) <= 1.3
    assert on_outline_share(laid, before) >= 0.9
    tips = corners[::2]
    assert np.linalg.norm(laid[None] - tips[:, None], axis=-1).min(axis=1).max() < 0.1
    assert region_iou(positions, laid, "alpha") >= 0.9
    assert true_shape_iou(laid, "star", "alpha") >= true_shape_iou(positions, "star", "alpha") - 0.02


def diamond_formation() -> Formation:
    positions, _ = found("diamond", edge=10, inside=6)
    return Formation(positions=positions, prompt="a diamond", score=0.0, contour="hull",
                     params={"spacing": 0.05})


def test_the_layout_is_kept_when_the_scorer_rates_it_as_the_search_formation():
    formation = diamond_formation()

    choice = choose_layout(formation, IouScorer(), search_spacing(formation))

    assert choice.kept == "outline"
    assert choice.layout_score >= choice.search_score - KEEP_TOLERANCE
    np.testing.assert_array_equal(choice.even, outline_layout(formation.positions, "hull", search_spacing(formation)))
    if choice.even_score >= choice.search_score - KEEP_TOLERANCE:  # nothing to polish: the even layout as it is
        assert choice.polish_evaluations == 0 and choice.layout_score == choice.even_score
        np.testing.assert_array_equal(choice.laid, choice.even)
    np.testing.assert_array_equal(choice.formation.positions, choice.laid)
    assert choice.formation.score == choice.layout_score and choice.formation.prompt == "a diamond"


class CentreInk:
    """A scorer that likes ink in the middle of the drawing: it prefers robots inside the outline."""

    id, image_size = "stub:centre-ink", 96

    def set_prompt(self, text: str) -> None:
        pass

    def score(self, images: np.ndarray) -> np.ndarray:
        middle = images[:, 36:60, 36:60]
        return (middle < 128).mean(axis=(1, 2))


def test_the_search_formation_is_kept_when_the_layout_scores_lower():
    formation = diamond_formation()

    choice = choose_layout(formation, CentreInk(), search_spacing(formation), budget=0)

    assert choice.kept == "found"
    assert choice.layout_score < choice.search_score - KEEP_TOLERANCE
    assert choice.polish_evaluations == 0 and choice.layout_score == choice.even_score
    np.testing.assert_array_equal(choice.formation.positions, formation.positions)
    assert choice.formation.score == choice.search_score


def test_the_polished_even_layout_is_kept_when_the_polish_brings_it_within_the_tolerance():
    """CentreInk rates the even ring below the found formation's robots inside; the polish may shrink and
    move the outline, which brings its line into the middle, and keeps its lights even."""
    formation = diamond_formation()

    choice = choose_layout(formation, CentreInk(), search_spacing(formation))

    assert choice.even_score < choice.search_score - KEEP_TOLERANCE <= choice.layout_score
    assert choice.kept == "outline" and 0 < choice.polish_evaluations <= BUDGET * SHIFTS ** 2
    np.testing.assert_array_equal(choice.formation.positions, choice.laid)
    own = formation_outline(choice.laid, "hull")
    assert on_outline_share(choice.laid, own) == 1.0 and largest_dark_stretch(choice.laid, own) <= EVEN_STRETCH
    assert pairwise(choice.laid).min() >= search_spacing(formation) * np.ptp(choice.laid, axis=0).max() / \
        np.ptp(formation.positions, axis=0).max() * (1 - 1e-9)  # the spacing, as a share of the span


def test_the_search_formation_is_kept_when_its_robots_do_not_fit_at_the_spacing():
    formation = diamond_formation()

    choice = choose_layout(formation, IouScorer(), spacing=30.0)

    assert choice.kept == "found" and choice.layout_score is None and choice.laid is None
    np.testing.assert_array_equal(choice.formation.positions, formation.positions)


def test_search_spacing_is_the_share_of_the_span_in_canvas_units():
    formation = diamond_formation()
    assert search_spacing(formation) == pytest.approx(0.05 * 0.7 * CANVAS)


def squashed_diamond() -> np.ndarray:
    """A diamond found a fifth too flat: the even layout on its outline scores below a true diamond."""
    positions, _ = found("diamond", edge=30, inside=6)
    return CENTRE + (positions - CENTRE) * [1.0, 0.8]


@contextmanager
def iou_steady(prompt: str, contour: str = "hull"):
    scorer = IouScorer()
    scorer.set_prompt(prompt)
    with Evaluator(scorer, contour) as evaluate:
        yield steady_score(evaluate)


def test_the_polish_raises_the_score_and_its_lights_stay_even_on_their_outline_near_the_found_one():
    laid = outline_layout(squashed_diamond(), "hull")
    with iou_steady("a diamond") as score:
        [start] = score(laid[None])

        polished = polish_layout(laid, start, score, "hull", 0.0, target=1.0, seed=3, budget=96)

        assert polished.score > start  # the IoU scorer rewards undoing the squash
        assert polished.score == pytest.approx(score(polished.positions[None])[0])
        assert 0 < polished.tries <= 96
        own = formation_outline(polished.positions, "hull")
        assert polished.positions.shape == laid.shape
        assert on_outline_share(polished.positions, own) == 1.0
        assert largest_dark_stretch(polished.positions, own) <= EVEN_STRETCH
        # size and place are free; the shape stays within the drift (the lights' own outline, a hair inside the moved one)
        assert shape_distance(shape_region(own), shape_region(formation_outline(laid, "hull"))) <= SHAPE_DRIFT + 0.002
        again = polish_layout(laid, start, score, "hull", 0.0, target=1.0, seed=3, budget=96)
        np.testing.assert_array_equal(again.positions, polished.positions)


def test_the_polish_never_lowers_the_score_and_scores_nothing_at_the_target():
    laid = outline_layout(squashed_diamond(), "hull")
    calls = []

    def worse_off(formations):  # every try scores below the start: the start comes back
        calls.append(len(formations))
        return np.full(len(formations), -1.0)

    kept = polish_layout(laid, 0.5, worse_off, "hull", 0.0, target=1.0, budget=64)
    assert kept.score == 0.5 and sum(calls) == kept.tries > 0
    np.testing.assert_array_equal(kept.positions, laid)

    calls.clear()
    done = polish_layout(laid, 0.5, worse_off, "hull", 0.0, target=0.5)
    assert done.tries == 0 and calls == []


def test_the_polish_keeps_an_alpha_outlines_lights_even():
    laid = outline_layout(found("star", edge=50, inside=6)[0], "alpha")
    with iou_steady("a star", "alpha") as score:
        [start] = score(laid[None])

        polished = polish_layout(laid, start, score, "alpha", 0.0, target=1.0, seed=1, budget=32)

        own = formation_outline(polished.positions, "alpha")
        assert polished.score >= start
        assert on_outline_share(polished.positions, own) == 1.0
        assert largest_dark_stretch(polished.positions, own) <= EVEN_STRETCH


def test_a_steady_score_is_the_mean_over_sub_pixel_shifts():
    scorer = IouScorer()
    scorer.set_prompt("a diamond")
    drawer = Drawer(scorer.image_size, "hull")
    positions = squashed_diamond()
    pixel = CANVAS / (scorer.image_size - 1 - 2 * 0.04 * scorer.image_size)  # the drawer's 4 % margin
    offsets = np.array([[dx, dy] for dy in (-0.25, 0.25) for dx in (-0.25, 0.25)]) * pixel
    assert SHIFTS ** 2 == len(offsets)

    with Evaluator(scorer, "hull") as evaluate:
        [steady] = steady_score(evaluate)(positions[None])

    each = scorer.score(drawer.draw(positions[None] + offsets[:, None]).images)
    assert steady == pytest.approx(each.mean())
