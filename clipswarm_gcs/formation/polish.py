"""Polish the even layout with the scorer and keep it or the found formation.

The search's formation is the one the scorer rated highest of thousands, dots
inside and uneven gaps included; the same outline lit evenly
(`layout.outline_layout`) has none of that search behind it, and the bundled
scorer rates it a few hundredths lower. Two things here make the comparison
fair to it, and neither touches the lights' even spacing:

- **Steady scores.** Moving a drawing by less than one of the scorer's pixels
  changes the bundled scorer's score by 0.013 (standard deviation, pooled over
  the 20 found formations of `scripts/eval_layout.py` at n 400 and their even
  layouts; one formation's 32 shifts range up to 0.10). The search keeps the
  best of thousands of draws of that noise, so its formation's score is partly
  the luck of its pixel alignment (0.003-0.05 above its own mean over a 3 x 3
  grid of shifts a third of a pixel apart; the even layout's moves by 0.01 at
  most, either way). `steady_score` scores every
  formation as the mean over a `SHIFTS` x `SHIFTS` grid of sub-pixel shifts,
  so the found one and the even one are compared on their shapes.
- **A polish.** `polish_layout` gives the even layout a short search of its
  own over formations that are always evenly lit: each try moves a few of the
  outline's corners (the vertices that keep a robot, `layout.outline_corners`;
  the outline between two corners follows them linearly, so straight edges
  stay straight) or scales and shifts the whole outline, and lays the robots
  on the moved outline by `outline_layout`'s rules (`layout.lay_on_outline`).
  The best try so far is the next start; the step shrinks after a batch that
  finds nothing better; it stops at the target score, the budget or the least
  step. Corner moves are small and, size and place aside, the outline's shape
  may get no further than `SHAPE_DRIFT` (1 - IoU) from the found one, so a
  polish tunes the outline, it does not draw another one: no true shape's IoU
  can fall by more.

`choose_layout` keeps the polished even layout when its steady score is no more
than `KEEP_TOLERANCE` below the found formation's.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from clipswarm_gcs.formation.evaluate import Evaluator
from clipswarm_gcs.formation.layout import (IOU_RESOLUTION, LayoutError, arc_lengths, formation_outline,
                                            lay_on_outline, outline_corners, outline_layout, outline_unit,
                                            shape_distance, shape_region)
from clipswarm_gcs.formation.params import ContourKind
from clipswarm_gcs.formation.scorers import Scorer
from clipswarm_gcs.formation.types import CANVAS, Formation

KEEP_TOLERANCE = 0.02
"""How much lower the even layout's steady score may be and still be kept. Measured on the 40 formations
(found and even) of `scripts/eval_layout.py` at n 400: a steady score moves by 0.006 (pooled standard
deviation; at most 0.013) when its grid of shifts moves by a random sub-pixel offset, so a difference of
two has a standard deviation of 0.009, and 0.02 is about two of those: differences that small are the
scorer reading pixels, not a different shape."""
SHIFTS = 2
"""A steady score is the mean over SHIFTS x SHIFTS drawings shifted by sub-pixel offsets (a grid of
1 / SHIFTS of a pixel of the scorer's drawing, centred)."""
BUDGET = 384
"""Most formations a polish tries: 1536 drawings at `SHIFTS` ** 2 a try, a few seconds of the bundled
scorer, about 3 % of a reduced search's evaluations (n 400, 15 iterations)."""
BATCH = 16
"""Tries per scorer call (64 drawings, the search's batch size)."""
STEP = 0.03
"""Standard deviation of a corner's first moves, in units of the square root of the area the outline
encloses (2 canvas units on a 70-unit diamond), and of the whole outline's first scale and shift."""
SHRINK = 0.9
"""The step shrinks by this after a batch that improves nothing."""
LEAST_STEP = 0.003
"""Below this step a move shifts a corner by a fraction of a pixel of the scorer's drawing: the polish stops."""
SHAPE_DRIFT = IOU_RESOLUTION
"""Most a polished outline's shape may get from the found one's (`layout.shape_distance`, 1 - IoU of the
two centred and scaled to area 1): so no true shape's IoU can fall by more than `true_shape_iou` can
resolve (0.003: one hull reads that far apart from itself by the robots on its edges). A polish tunes the
outline's shape, it does not redraw it. Its size and place on the canvas are free (the planner scales a
formation to the show's size, so the sky shows the same), and the bundled scorer's lights drawing cares
for them: a 70-robot diamond's even layout scored 0.2 higher at another size. A bound on how far any point
moves (0.015 square-root-area units) let the scorer's preference for a slightly skewed triangle cost its
true-shape IoU 0.014, and kept the even layout in 12 of the eval's 20 runs (9 at this bound). It is measured
on the moved outline, not the one its lights draw once laid: lights re-laid on an alpha outline blunt its
notches a little on their own, which is `outline_layout`'s doing, not the polish's."""
MOVED = (1, 2, 3)
"""How many corners one try moves, drawn evenly."""
WHOLE = 0.25
"""Share of the tries that scale and shift the whole outline instead of moving corners."""

Score = Callable[[np.ndarray], np.ndarray]
"""(n, m, 2) formations -> (n,) scores."""


def steady_score(evaluate: Evaluator) -> Score:
    """Formations scored as the mean over the `SHIFTS` x `SHIFTS` sub-pixel shifts of their drawing.

    The evaluator's scorer must have its prompt set. Every formation costs
    `SHIFTS` ** 2 drawings.
    """
    drawer = evaluate.drawer
    pixel = float(drawer.to_canvas(np.array([1.0, 0.0]))[0] - drawer.to_canvas(np.array([0.0, 0.0]))[0])
    grid = ((np.arange(SHIFTS) + 0.5) / SHIFTS - 0.5) * pixel
    offsets = np.stack(np.meshgrid(grid, grid), axis=-1).reshape(-1, 2)

    def score(formations: np.ndarray) -> np.ndarray:
        n, m, _ = formations.shape
        shifted = (formations[:, None] + offsets[None, :, None]).reshape(-1, m, 2)
        return evaluate(shifted).scores.reshape(n, len(offsets)).mean(axis=1)

    return score


@dataclass(frozen=True)
class Polished:
    """The best evenly lit formation a polish found, its score, and how many formations it scored."""

    positions: np.ndarray
    score: float
    tries: int


def polish_layout(laid: np.ndarray, laid_score: float, score: Score, contour: ContourKind, spacing: float,
                  target: float, seed: int = 0, budget: int = BUDGET) -> Polished:
    """The evenly lit formation (starting from `laid`, `outline_layout`'s) that scores highest within the budget.

    `laid_score` is `laid`'s own score: the polish never returns less, and
    nothing is scored when it reaches `target` already. It stops as soon as a
    try reaches `target`, after `budget` tries, or when the step is below
    `LEAST_STEP`. A try whose moved outline's shape gets further than
    `SHAPE_DRIFT` from `laid`'s is not laid, scored or counted. `spacing`
    (canvas units) holds as a share of the formation's span: an outline scaled
    larger keeps its robots proportionally further apart. Deterministic given
    `seed` and a deterministic `score`.
    """
    rng = np.random.default_rng(seed)
    robots, span = len(laid), float(np.ptp(laid, axis=0).max())
    start = formation_outline(laid, contour)
    unit, shape = outline_unit(start), shape_region(start)
    best, best_score, used, step = np.asarray(laid, float), float(laid_score), 0, STEP
    while best_score < target and used + BATCH <= budget and step >= LEAST_STEP:
        loops = formation_outline(best, contour)
        corners = outline_corners(loops, robots, spacing)
        tries = []
        for _ in range(BATCH):
            moved = (_moved_whole(loops, rng, step) if rng.random() < WHOLE
                     else _moved_corners(loops, corners, rng, step * unit))
            if shape_distance(shape_region(moved), shape) > SHAPE_DRIFT:
                continue
            try:
                tries.append(lay_on_outline(moved, robots, contour, spacing * _span(moved) / span))
            except LayoutError:
                continue
        scores = np.asarray(score(np.stack(tries)), float) if tries else np.empty(0)
        used += len(tries)
        if len(tries) and scores.max() > best_score:
            best, best_score = tries[int(scores.argmax())], float(scores.max())
        else:
            step *= SHRINK
    return Polished(best, best_score, used)


def _moved_corners(loops: list[np.ndarray], corners: list[tuple[int, int]], rng: np.random.Generator,
                   sigma: float) -> list[np.ndarray]:
    """The outline with a few corners moved (normal, `sigma` canvas units) and every vertex between two
    corners moved by the share of each that its arc length puts it at, so that straight edges stay straight."""
    moves = np.zeros((len(corners), 2))
    chosen = rng.choice(len(corners), min(int(rng.choice(MOVED)), len(corners)), replace=False)
    moves[chosen] = rng.normal(0.0, sigma, (len(chosen), 2))
    out = []
    for i, loop in enumerate(loops):
        mine = sorted((v, k) for k, (j, v) in enumerate(corners) if j == i)
        if not mine:
            out.append(loop)
            continue
        cum = arc_lengths(loop)
        at = cum[[v for v, _ in mine]]
        pinned = moves[[k for _, k in mine]]
        # arc lengths of the corners wrapped around once either side, so every vertex lies between two
        arcs = np.concatenate([at - cum[-1], at, at + cum[-1]])
        shift = np.stack([np.interp(cum[:-1], arcs, np.tile(pinned[:, d], 3)) for d in range(2)], axis=1)
        out.append(np.clip(loop + shift, 0.0, CANVAS))
    return out


def _moved_whole(loops: list[np.ndarray], rng: np.random.Generator, step: float) -> list[np.ndarray]:
    """The outline scaled about its centre by 1 + a normal draw (`step`) and shifted by `step` of its span:
    its size and place on the scorer's drawing, neither its proportions nor its turn, which the true shape's
    IoU would see (a stretched square scored higher on the bundled scorer and judged lower)."""
    centre, span = _centre(loops), _span(loops)
    scale, shift = 1.0 + rng.normal(0.0, step), rng.normal(0.0, step * span, 2)
    return [np.clip(centre + (loop - centre) * scale + shift, 0.0, CANVAS) for loop in loops]


def _centre(loops: list[np.ndarray]) -> np.ndarray:
    """The centre of the outline's bounding box, the point `_moved_whole` scales about."""
    every = np.vstack(loops)
    return (every.min(axis=0) + every.max(axis=0)) / 2


def _span(loops: list[np.ndarray]) -> float:
    return float(np.ptp(np.vstack(loops), axis=0).max())


# --------------------------------------------------------------------------- keep or revert

@dataclass(frozen=True)
class LayoutChoice:
    """What `choose_layout` kept, and the steady scores it decided on."""

    formation: Formation  # the kept one, its score the steady score it got here
    kept: Literal["outline", "found"]
    search_score: float  # the search's formation, steady score
    layout_score: float | None  # the polished even layout's; None when it could not be made
    laid: np.ndarray | None  # the polished even layout, kept or not; None when it could not be made
    even: np.ndarray | None = None  # the even layout before the polish (`outline_layout`)
    even_score: float | None = None  # its steady score
    polish_evaluations: int = 0  # drawings the polish scored
    reason: str = ""  # why the even layout could not be made


def choose_layout(formation: Formation, scorer: Scorer, spacing: float, tolerance: float = KEEP_TOLERANCE,
                  budget: int = BUDGET) -> LayoutChoice:
    """Re-place the found formation's robots evenly (`outline_layout`), polish that with the scorer
    (`polish_layout`, up to `budget` tries) when it scores more than `tolerance` below the search's
    formation, and keep it only if it then scores no more than `tolerance` below.

    All are drawn as the search drew them (its contour and drawing) and scored
    here with the formation's own prompt by `steady_score`, so the comparison
    is like for like whatever scorer found the formation and whatever pixel
    alignment its best score came from. When the robots cannot be re-placed
    nothing is scored and the formation comes back as it is.
    """
    try:
        laid = outline_layout(formation.positions, formation.contour, spacing)
    except LayoutError as err:
        return LayoutChoice(formation, "found", formation.score, None, None, reason=str(err))
    scorer.set_prompt(formation.prompt)
    with Evaluator(scorer, formation.contour, formation.params.get("drawing", "contour")) as evaluate:
        score = steady_score(evaluate)
        before, even = (float(s) for s in score(np.stack([formation.positions, laid])))
        polished = polish_layout(laid, even, score, formation.contour, spacing,
                                 before - tolerance, seed=formation.seed, budget=budget)
    after = polished.score
    kept: Literal["outline", "found"] = "outline" if after >= before - tolerance else "found"
    chosen = replace(formation, positions=polished.positions, score=after) if kept == "outline" else \
        replace(formation, score=before)
    return LayoutChoice(chosen, kept, before, after, polished.positions, laid, even, polished.tries * SHIFTS ** 2)
