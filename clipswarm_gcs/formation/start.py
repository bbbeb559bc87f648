"""Step 1 of Algorithm 1: the first population, uniform formations and a warm start.

The paper seeds its first population with "predefined formations (square,
triangle, circle, inverted triangle, hexagon) and some random modifications of
them". `--warm-start` picks how: "paper" is that (each shape as is, then
modifications that keep the shape: robots partly inside, jittered, scaled and
moved); "extended" (the default) also turns and stretches some and dents
others into star-like outlines, and, where the scorer knows drawings of the
shapes nearest the prompt (the bundled model's `known_shapes`), gives half the
warm start to those: this project's extension. "none" starts from uniform
formations only. Any search method starts from here.

Why the known drawings: a cat, a key or an anchor lies hundreds of robot moves
from any of the five predefined outlines, through formations that score no
better, so no search budget a user waits for gets there by small moves. The
model's own silhouettes of its nearest shapes put such outlines in the first
population, and the search then climbs what the model judges from there.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from clipswarm_gcs.formation.params import WarmStart
from clipswarm_gcs.formation.shapes import PREDEFINED, SHAPES, Shape, place, sample_formation
from clipswarm_gcs.formation.types import CANVAS

WARM_SHARE = 0.3
"""Share of the first population the warm start fills; the paper says only "some"."""
WARM_SIZE = 0.7 * CANVAS
"""Side of the bounding box of an unmodified predefined formation, centred on the canvas."""
WARM_STRETCH = 2.0
"""Largest aspect ratio a warm-start modification stretches a predefined formation by."""
WARM_LOBES = (3, 8)
"""Fewest and most notches a dented warm-start formation has."""
WARM_DENT = (0.3, 0.65)
"""Shallowest and deepest notch of a dented warm-start formation, as a share of the radius."""
WARM_KINDS: dict[str, tuple[str, ...]] = {"paper": ("keep",), "extended": ("dent", "keep", "turn"), "none": ()}
"""Each warm start's modifications, one round of the five predefined shapes each, in turn."""
KNOWN_SHARE = 0.5
"""Share of the extended warm start that the scorer's known shapes fill, when it has some."""


def random_formations(rng: np.random.Generator, count: int, robots: int) -> np.ndarray:
    """Steps 1 and 11: (count, robots, 2) robots uniform over the canvas."""
    return rng.uniform(0.0, CANVAS, (count, robots, 2))


def dent(pts: np.ndarray, rng: np.random.Generator, lobes: tuple[int, int] = WARM_LOBES,
         depth: tuple[float, float] = WARM_DENT) -> np.ndarray:
    """Pull points towards their centroid at k evenly spaced notches: a convex outline becomes a star.

    The radius is scaled by 1 - d * w(angle), w a triangle wave with k
    periods, 0 at the lobes' tips and 1 mid-notch (k drawn from `lobes`, d
    from `depth`, both inclusive ranges). One lobe points straight up, as
    people draw a star; a turned star is far from an upright one in many
    robots' moves, and the search is asked for upright shapes. Scaling along
    rays keeps interior points inside the dented outline of a star-shaped one.
    """
    k, d = rng.integers(lobes[0], lobes[1] + 1), rng.uniform(*depth)
    c = pts.mean(axis=0)
    u = (k * np.arctan2(*(pts - c).T[::-1]) / (2 * np.pi) - k / 4) % 1.0
    return c + (pts - c) * (1 - d * (1 - np.abs(2 * u - 1)))[:, None]


def warm_kind(i: int, warm_start: WarmStart = "extended", shapes: int = len(PREDEFINED)) -> str:
    """What `warm_start_formations` makes its i-th formation from `shapes` outlines taken in turn: "as is" or
    one of the warm start's `WARM_KINDS`."""
    kinds = WARM_KINDS[warm_start]
    if i < shapes or not kinds:
        return "as is"
    return kinds[(i // shapes) % len(kinds)]


def warm_start_formations(rng: np.random.Generator, robots: int, count: int,
                          warm_start: WarmStart = "extended", shapes: Sequence[Shape] | None = None) -> np.ndarray:
    """Step 1's warm start: `count` formations, each predefined one as is first, then modifications in turn.

    As is: every robot evenly on the outline, centred, `WARM_SIZE` across. A
    modification puts 60-100 % of the robots on the outline and the rest
    inside, jitters them, and scales (40-80 % of the canvas) and moves it.
    Rounds of modifications take the warm start's `WARM_KINDS` in turn: "keep"
    keeps the shape (all the paper's are these), "dent" makes a star-like
    outline (`dent`), "turn" turns it by any angle and then stretches it along
    the canvas axes (aspect up to `WARM_STRETCH`). The paper leaves its
    "random modifications" open; the extended ones put shapes the five do not
    name within reach of Algorithm 1's small moves: a square turned 45 degrees
    and stretched upright is a diamond, and a kite lies a few single-robot
    moves from one, while a concave outline is many moves of many robots from
    any convex one.

    `shapes` (the scorer's known shapes) replaces the five predefined ones.
    """
    outlines = [SHAPES[name] for name in PREDEFINED] if shapes is None else list(shapes)
    out = []
    for i in range(count):
        shape = outlines[i % len(outlines)]
        kind = warm_kind(i, warm_start, len(outlines))
        if kind == "as is":
            out.append(place(sample_formation(shape, robots, rng), WARM_SIZE, np.full(2, CANVAS / 2)))
            continue
        pts = sample_formation(shape, robots, rng, on_contour=rng.uniform(0.6, 1.0), jitter=rng.uniform(0, 0.03))
        if kind == "turn":
            aspect = np.sqrt(WARM_STRETCH ** rng.uniform(-1, 1))
            turn = rng.uniform(0, 2 * np.pi)
            c, s = np.cos(turn), np.sin(turn)
            pts = (pts @ np.array([[c, s], [-s, c]])) * [1 / aspect, aspect]
        elif kind == "dent":
            pts = dent(pts, rng)
        size = rng.uniform(0.4, 0.8) * CANVAS
        room = (CANVAS - size) / 2
        out.append(place(pts, size, CANVAS / 2 + rng.uniform(-room, room, 2)))
    return np.clip(np.stack(out), 0.0, CANVAS)


def initial_population(rng: np.random.Generator, population: int, robots: int, warm_start: WarmStart = "extended",
                       known: Sequence[Shape] = ()) -> np.ndarray:
    """Step 1: `population` uniform formations, the first `WARM_SHARE` of them replaced by the warm start.

    `known`: the scorer's drawings of the shapes nearest the prompt; the
    extended warm start gives them `KNOWN_SHARE` of its formations (the paper's
    and none ignore them).
    """
    pop = random_formations(rng, population, robots)
    if warm_start == "none":
        return pop
    count = min(population, max(len(PREDEFINED), round(WARM_SHARE * population)))
    if warm_start == "extended" and known:
        mine = min(count - len(PREDEFINED), max(len(known), round(KNOWN_SHARE * count)))
        # the paper's modifications only, which keep the shape: a cat turned on its side or dented is no
        # longer the cat the prompt asked for
        pop[:mine] = warm_start_formations(rng, robots, mine, "paper", known)
        pop[mine:count] = warm_start_formations(rng, robots, count - mine, warm_start)
    else:
        pop[:count] = warm_start_formations(rng, robots, count, warm_start)
    return pop
