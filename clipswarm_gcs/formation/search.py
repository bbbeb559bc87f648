"""Algorithm 1 of CLIPSwarm: a Monte-Carlo (particle-filter-like) search from a prompt to a formation.

Every iteration draws the population (step 3), scores the drawings (step 4),
keeps the `best` formations BF and the best one B (step 5), samples `sampled`
formations NF in proportion to score (step 6) and breeds the next population
(steps 7-11), laid out in this order:

    BF | alter_best(BF) | random_actions_interior(BF, h) | random_actions(NF) | random(r, m)
    b  + bm             + h*b                             + k                 + r            = n

With Table 1 (n 1600, b 40, h 5, k 250, r 230) alter_best fills the remaining
880 = 22 per best formation: for each, one variant with its interior robots
moved onto the contour, and 21 with a single robot moved by U(-lim, lim)^2.

The canvas is the fixed square [0, CANVAS]^2 = [0, 100]^2 in canvas units
(`types.CANVAS`): random formations are uniform over it, every move is clipped
to it, and lim = 2 units is 2 % of its side. All randomness comes from one
`numpy.random.Generator` seeded by `seed`, in a fixed order, and drawing and
scoring are deterministic, so a seed reproduces a run on the same machine.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass
from typing import Any
from time import perf_counter

import numpy as np
from scipy.spatial import cKDTree

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.formation.render import CONTOURS, ContourKind, Drawer, region_outline
from clipswarm_gcs.formation.scorers import Scorer
from clipswarm_gcs.formation.shapes import PREDEFINED, SHAPES, place, sample_formation
from clipswarm_gcs.formation.types import CANVAS, Formation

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
WARM_KINDS = ("dent", "keep", "turn")
"""The warm start's modifications, one round of the five predefined shapes each, in turn."""


@dataclass(frozen=True)
class SearchParams:
    """Algorithm 1's parameters; defaults are the paper's Table 1 (and its 50 iterations)."""

    robots: int = 70  # m
    iterations: int = 50  # it
    population: int = 1600  # n
    best: int = 40  # b
    sampled: int = 250  # k: drawn in proportion to score, then every robot moved
    interior: int = 5  # h: variants per best formation with only interior robots moved
    random: int = 230  # r: fresh uniform formations per iteration
    lim: float = 2.0  # largest move per coordinate, canvas units
    contour: ContourKind = "hull"  # "hull" (the paper) | "alpha" (arXiv 2403.13467)
    warm_start: bool = True  # seed iteration 1 with the predefined formations
    batch_size: int = 64  # drawings per scorer call
    spacing: float = 0.0  # closest two robots may be, as a fraction of the formation's span (0: any)

    def __post_init__(self) -> None:
        checks = [
            (self.robots >= 3, f"robots must be at least 3 to enclose a shape, got {self.robots}"),
            (self.iterations >= 1, f"iterations must be at least 1, got {self.iterations}"),
            (self.best >= 1, f"best must be at least 1, got {self.best}"),
            (min(self.sampled, self.interior, self.random) >= 0,
             "sampled, interior and random must not be negative"),
            (self.lim > 0, f"lim must be positive (canvas units), got {self.lim}"),
            (self.contour in CONTOURS, f"contour must be one of {', '.join(CONTOURS)}, got {self.contour!r}"),
            (self.batch_size >= 1, f"batch size must be at least 1, got {self.batch_size}"),
            (0 <= self.spacing < 1, f"spacing must be a fraction of the span in [0, 1), got {self.spacing}"),
        ]
        for ok, message in checks:
            if not ok:
                raise UserError(message)
        if self.altered < self.best:
            low = self.population - self.altered + self.best
            raise UserError(f"population {self.population} is too small for best {self.best}, interior "
                            f"{self.interior}, sampled {self.sampled} and random {self.random}: alter_best needs "
                            f"at least one formation per best one; use a population of at least {low}")

    @classmethod
    def scaled(cls, population: int | None = None, **overrides: Any) -> "SearchParams":
        """Table 1 with b, k and r scaled to `population` (n), so a quick search is one setting, not
        four; explicit `overrides` win."""
        given: dict[str, Any] = {}
        if population is not None and population != cls.population:
            f = population / cls.population
            given = dict(population=population, best=max(1, round(cls.best * f)),
                         sampled=round(cls.sampled * f), random=round(cls.random * f))
        return cls(**{**given, **{k: v for k, v in overrides.items() if v is not None}})

    @property
    def altered(self) -> int:
        """bm: what alter_best makes, the rest of n = b + bm + h*b + k + r."""
        return self.population - self.best * (1 + self.interior) - self.sampled - self.random

    def sizes(self) -> dict[str, int]:
        """The parts of every population after the first, in their order."""
        return {"best": self.best, "altered": self.altered, "interior": self.best * self.interior,
                "sampled": self.sampled, "random": self.random}


@dataclass(frozen=True)
class Iteration:
    """What one iteration found, handed to the progress callback."""

    iteration: int  # 1-based
    iterations: int
    best_score: float  # B's score in this iteration
    best_positions: np.ndarray  # B, (m, 2) canvas units, a copy
    evaluations: int  # drawings scored so far
    seconds: float  # since the first drawing

    @property
    def evals_per_second(self) -> float:
        return self.evaluations / self.seconds if self.seconds > 0 else 0.0


def selection_probabilities(scores: np.ndarray) -> np.ndarray:
    """Step 6's probabilities: proportional to score minus the population's lowest score.

    Plain proportional selection barely selects on CLIP cosines, which sit
    within ~0.2-0.35 (the best is drawn only ~1.5x as often as the worst).
    Shifting by the minimum keeps "proportional to score" while spreading the
    odds over the population's actual range, needs no temperature to tune and
    works unchanged for any scorer's scale (cosines, IoU). All equal: uniform.
    """
    shifted = scores - scores.min()
    total = shifted.sum()
    return shifted / total if total > 0 else np.full(len(scores), 1.0 / len(scores))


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


def warm_kind(i: int) -> str:
    """What `warm_start_formations` makes its i-th formation: "as is" or one of `WARM_KINDS`."""
    if i < len(PREDEFINED):
        return "as is"
    return WARM_KINDS[(i // len(PREDEFINED)) % len(WARM_KINDS)]


def warm_start_formations(rng: np.random.Generator, robots: int, count: int) -> np.ndarray:
    """Step 1's warm start: `count` formations, each predefined one as is first, then modifications in turn.

    As is: every robot evenly on the outline, centred, `WARM_SIZE` across. A
    modification puts 60-100 % of the robots on the outline and the rest
    inside, jitters them, and scales (40-80 % of the canvas) and moves it.
    Rounds of modifications take `WARM_KINDS` in turn: "dent" makes a
    star-like outline (`dent`), "keep" keeps the shape, "turn" turns it by any
    angle and then stretches it along the canvas axes (aspect up to
    `WARM_STRETCH`). The paper leaves its "random modifications" open; these
    put shapes the five do not name within reach of Algorithm 1's small
    moves: a square turned 45 degrees and stretched upright is a diamond, and
    a kite lies a few single-robot moves from one, while a concave outline is
    many moves of many robots from any convex one.
    """
    out = []
    for i in range(count):
        shape = SHAPES[PREDEFINED[i % len(PREDEFINED)]]
        kind = warm_kind(i)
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


def initial_population(rng: np.random.Generator, params: SearchParams) -> np.ndarray:
    """Step 1: n uniform formations, the first `WARM_SHARE` of them replaced by the warm start when enabled."""
    pop = random_formations(rng, params.population, params.robots)
    if params.warm_start:
        count = min(params.population, max(len(PREDEFINED), round(WARM_SHARE * params.population)))
        pop[:count] = warm_start_formations(rng, params.robots, count)
    return pop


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


def next_population(rng: np.random.Generator, params: SearchParams, population: np.ndarray, scores: np.ndarray,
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
        spread(part, params.spacing)
    return parts


def spread(formations: np.ndarray, spacing: float, rounds: int = 30) -> np.ndarray:
    """Push apart, in place, robots closer than `spacing` x their formation's span.

    Drones need metres between them: the planner scales a formation to the
    show size and refuses it when two points land closer than the minimum
    separation, so the search keeps its formations flyable (an extension of
    Algorithm 1; spacing 0 is the paper). Each round moves both robots of a
    too-close pair apart by half the shortfall (and 1 % more, so that pushes
    settle); coincident robots separate along a fixed direction, so the result
    stays deterministic. Close pairs come from a k-d tree per formation: few
    robots are ever close, so this costs far less than all m^2 pairs.
    """
    m = formations.shape[1]
    if spacing <= 0 or m < 2:
        return formations
    tie = np.stack([np.cos(np.arange(m)), np.sin(np.arange(m))], axis=1)  # direction for coincident robots
    for f in formations:
        for _ in range(rounds):
            gap = spacing * float(np.ptp(f, axis=0).max())
            pairs = cKDTree(f).query_pairs(gap, output_type="ndarray")
            i, j = pairs[:, 0], pairs[:, 1]
            diff = f[i] - f[j]
            dist = np.linalg.norm(diff, axis=1)
            close = dist < gap
            if not close.any():
                break
            i, j, diff, dist = i[close], j[close], diff[close], dist[close]
            unit = np.where((dist > 1e-12)[:, None], diff / np.maximum(dist, 1e-12)[:, None], tie[i] - tie[j])
            push = 0.5 * ((gap - dist) + 0.01 * gap)[:, None] * unit
            delta = np.zeros_like(f)
            np.add.at(delta, i, push)
            np.add.at(delta, j, -push)
            np.clip(f + delta, 0.0, CANVAS, out=f)
    return formations


class _Evaluator:
    """Steps 3-4 over a population, batch by batch: batch i+1 is drawn in a thread while batch i is scored.

    Two drawers take turns, so a batch's drawings stay valid while it is scored.
    Torch releases the GIL while it encodes: with a GPU the CPU draws while the
    GPU encodes; on a CPU-only machine drawing costs ~2 % of encoding anyway.
    """

    def __init__(self, scorer: Scorer, contour: ContourKind, batch_size: int) -> None:
        self.scorer, self.batch_size = scorer, batch_size
        self.drawers = (Drawer(scorer.image_size, contour), Drawer(scorer.image_size, contour))
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="draw")

    def close(self) -> None:
        self._pool.shutdown()

    def __call__(self, population: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n,) scores and (n, m) on-contour flags of every formation."""
        n, m, _ = population.shape
        starts = range(0, n, self.batch_size)
        scores, on_contour = np.empty(n), np.empty((n, m), bool)

        def draw(j: int) -> Future:
            batch = population[starts[j]: starts[j] + self.batch_size]
            return self._pool.submit(self.drawers[j % 2].draw, batch)

        pending = draw(0)
        for j, start in enumerate(starts):
            drawings = pending.result()
            if j + 1 < len(starts):
                pending = draw(j + 1)
            stop = start + len(drawings.images)
            scores[start:stop] = self.scorer.score(drawings.images)
            on_contour[start:stop] = drawings.on_contour
        return scores, on_contour


def check_prompt(prompt: str) -> None:
    """A prompt must say something: checked before any model is loaded."""
    if not prompt.strip():
        raise UserError("the prompt is empty; describe a shape, e.g. \"a diamond\"")


def search(prompt: str, scorer: Scorer, params: SearchParams = SearchParams(), seed: int = 0,
           progress: Callable[[Iteration], None] | None = None) -> Formation:
    """Run Algorithm 1 and return the best formation any iteration found.

    The prompt is embedded once (`scorer.set_prompt`); `progress` is called
    after every iteration with its B and score, which also go to `history`.
    """
    check_prompt(prompt)
    scorer.set_prompt(prompt)
    rng = np.random.default_rng(seed)
    evaluate = _Evaluator(scorer, params.contour, params.batch_size)
    geometry = Drawer(scorer.image_size, params.contour)
    population = spread(initial_population(rng, params), params.spacing)
    history: list[float] = []
    best_score, best_positions = -np.inf, population[0]
    evaluations, start = 0, perf_counter()
    try:
        for it in range(1, params.iterations + 1):
            scores, on_contour = evaluate(population)
            evaluations += len(population)
            top = np.argsort(-scores, kind="stable")[: params.best]
            score = float(scores[top[0]])
            history.append(score)
            if score > best_score:
                best_score, best_positions = score, population[top[0]].copy()
            if progress is not None:
                progress(Iteration(it, params.iterations, score, population[top[0]].copy(), evaluations,
                                   perf_counter() - start))
            if it < params.iterations:
                parts = next_population(rng, params, population, scores, on_contour, top, geometry)
                population = np.concatenate(list(parts.values()))
    finally:
        evaluate.close()
    return Formation(positions=best_positions, prompt=prompt, score=best_score, contour=params.contour,
                     scorer=scorer.id, seed=seed, params=asdict(params), history=history)
