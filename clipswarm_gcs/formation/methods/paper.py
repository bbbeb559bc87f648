"""`--method paper`: the breeding steps 5-11 of CLIPSwarm's Algorithm 1, as the paper gives them.

Every iteration keeps the `best` formations BF (step 5), samples `sampled`
formations NF in proportion to score (step 6) and breeds the next population
(steps 7-11), laid out in this order:

    BF | alter_best(BF) | random_actions_interior(BF, h) | random_actions(NF) | random(r, m)
    b  + bm             + h*b                             + k                 + r            = n

With Table 1 (n 1600, b 40, h 5, k 250, r 230) alter_best fills the remaining
880 = 22 per best formation: for each, one variant with its interior robots
moved onto the contour, and 21 with a single robot moved by U(-lim, lim)^2.
Every move is clipped to the canvas; lim = 2 units is 2 % of its side. The
first population (step 1) is the shared `start.initial_population`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from clipswarm_gcs.formation.params import SearchParams
from clipswarm_gcs.formation.render import Drawer, region_outline
from clipswarm_gcs.formation.shapes import Shape
from clipswarm_gcs.formation.start import initial_population, random_formations
from clipswarm_gcs.formation.types import CANVAS

if TYPE_CHECKING:
    from clipswarm_gcs.formation.slope import Slope


def selection_probabilities(scores: np.ndarray) -> np.ndarray:
    """Step 6's probabilities: proportional to score, as the paper says.

    Scores below zero (the bundled scorer's margins, or any scorer's) cannot
    be probabilities, so all scores are then shifted up by the lowest one,
    which gets probability 0; scores that are all at least zero are used as
    they are (CLIP cosines: the best is drawn only ~1.5x as often as the worst,
    which is what the paper's selection does). All zero: uniform.
    """
    shifted = scores - min(float(scores.min()), 0.0)
    total = shifted.sum()
    return shifted / total if total > 0 else np.full(len(scores), 1.0 / len(scores))


def onto_contour(positions: np.ndarray, on_contour: np.ndarray, drawer: Drawer) -> np.ndarray:
    """Step 8's second kind: every robot not on the drawn contour moved to the nearest point of it."""
    px = drawer.to_pixels(positions)
    _, outlines = region_outline(px, drawer.size, drawer.contour)
    a = np.concatenate(outlines).astype(float) / 16  # fixed point -> pixels
    b = np.concatenate([np.roll(o, -1, axis=0) for o in outlines]).astype(float) / 16
    d = b - a
    t = np.einsum("psk,sk->ps", px[:, None] - a[None], d) / np.maximum((d * d).sum(1), 1e-12)
    q = a[None] + np.clip(t, 0, 1)[..., None] * d[None]  # (m, segments, 2) nearest point on each segment
    nearest = q[np.arange(len(px)), ((q - px[:, None]) ** 2).sum(-1).argmin(1)]
    moved = positions.copy()
    moved[~on_contour] = drawer.to_canvas(nearest[~on_contour])
    return moved


def alter_best(rng: np.random.Generator, bf: np.ndarray, bf_on_contour: np.ndarray, count: int, lim: float,
               drawer: Drawer) -> np.ndarray:
    """Step 8: `count` variants of BF, cycling over it; first each onto the contour, then one robot moved each."""
    b, m, _ = bf.shape
    out = bf[np.arange(count) % b]
    for j in range(b):
        out[j] = onto_contour(bf[j], bf_on_contour[j], drawer)
    moved = rng.integers(m, size=count - b)
    out[np.arange(b, count), moved] += rng.uniform(-lim, lim, (count - b, 2))
    return out


def random_actions_interior(rng: np.random.Generator, bf: np.ndarray, bf_on_contour: np.ndarray, h: int,
                            lim: float) -> np.ndarray:
    """Step 9: h variants of each best formation, every interior robot moved, contour robots fixed."""
    out = np.repeat(bf, h, axis=0)
    inside = ~np.repeat(bf_on_contour, h, axis=0)
    out += rng.uniform(-lim, lim, out.shape) * inside[..., None]
    return out


def random_actions(rng: np.random.Generator, nf: np.ndarray, lim: float) -> np.ndarray:
    """Step 10: every robot of every sampled formation moved by U(-lim, lim) per coordinate."""
    return nf + rng.uniform(-lim, lim, nf.shape)


def next_parts(rng: np.random.Generator, params: SearchParams, population: np.ndarray, scores: np.ndarray,
               on_contour: np.ndarray, top: np.ndarray, drawer: Drawer) -> dict[str, np.ndarray]:
    """Steps 6-11: the next population's parts (see `SearchParams.sizes`), keyed and in order.

    `top` are the indices of BF in `population`, best first; `on_contour` is
    step 3's split of every formation into contour and interior robots.
    """
    bf, bf_on = population[top], on_contour[top]
    nf = population[rng.choice(len(population), size=params.sampled, p=selection_probabilities(scores))]
    parts = {
        "best": bf,
        "altered": alter_best(rng, bf, bf_on, params.altered, params.lim, drawer),
        "interior": random_actions_interior(rng, bf, bf_on, params.interior, params.lim),
        "sampled": random_actions(rng, nf, params.lim),
        "random": random_formations(rng, params.random, params.robots),
    }
    for part in parts.values():
        np.clip(part, 0.0, CANVAS, out=part)
    return parts


class Paper:
    """Algorithm 1: `iterations` populations of n, the first from step 1, each next by steps 5-11 (`next_parts`),
    BF being the `best` highest-scoring formations."""

    name = "paper"

    def budget(self, params: SearchParams) -> int:
        return params.population * params.iterations

    def first_population(self, rng: np.random.Generator, params: SearchParams,
                         known: Sequence[Shape] = ()) -> np.ndarray:
        return initial_population(rng, params.population, params.robots, params.warm_start, known)

    def next_population(self, rng: np.random.Generator, params: SearchParams, population: np.ndarray,
                        scores: np.ndarray, on_contour: np.ndarray, drawer: Drawer, slope: Slope | None) -> np.ndarray:
        top = np.argsort(-scores, kind="stable")[: params.best]
        return np.concatenate(list(next_parts(rng, params, population, scores, on_contour, top, drawer).values()))


METHOD = Paper
