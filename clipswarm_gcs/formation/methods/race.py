"""`--method race`: the paper's score in a tenth of its evaluations, by racing a few formations' local searches.

What a search ends with depends mostly on where it starts. Near its best, the
bundled scorer's score is rugged at the pixel scale: a formation scaled by 5 %
loses more than the whole search gains in its last 40,000 evaluations, so each
good start is a basin of its own, and which basin a search climbs decides its
final score more than how long it climbs. Algorithm 1 pays for that with 1,600
formations an iteration, most of them far from its best (uniform ones, every
robot of score-sampled ones moved, its best scored again). This method spends
its evaluations on the basins instead, by successive halving (a racing
algorithm, as in Hyperband):

1. The first population is step 1's (`start.initial_population`, with the warm
   start), `FIRST` formations; its `LINEAGES` best start one lineage each.
2. Every iteration breeds `BROOD` children, shared evenly by the lineages
   alive: each moves one robot of its lineage's best (the paper's alter_best
   move) or, `FEW` of the time, two to four robots, by a step drawn
   log-uniformly from `STEPS`; `WARP` of them instead bend the formation
   smoothly (`warp`: robots near a centre move together, so a corner or an
   edge moves as one, which single-robot moves cannot do without first
   passing through worse formations), and `AFFINE` of them move the whole
   formation by an affine map (`affine`: scaled, turned, sheared and shifted
   by about a step at its edge), which a size or a lean needs. A child that
   beats its lineage's best replaces it.
3. The moves that beat their parent are merged: their moves added up, best
   first (2, 4, 8 or 16 of them; the largest three such merges), are scored in
   the next iteration. Small gains mostly add up, also where two moves share
   robots (a warp moves them all), and one merged child is one evaluation.
4. Every `ROUND` iterations the worse half of the lineages is dropped, until
   one is left, which climbs on until the race ends (below).

With a differentiable scorer (`slope`) every lineage's best also gets, every
iteration, `GRADIENT_STEPS` children moved along its score's gradient, the
largest robot move being the lineage's `reach` times each factor; `reach`
becomes the winning child's (at most the largest of `STEPS`), or halves when
none won. A gradient costs `slope.GRADIENT_COST` evaluations, and these
children come on top of the brood. Near a good formation the gradient says
which of the 2m coordinates to move and how far, which random moves find one
in hundreds of tries: on the bench the diamond of seed 1 scores 0.310 at 8,000
evaluations with it, 0.272 without.

After `EPOCH` evaluations a second race starts from a fresh first population,
and after two the better race's last lineage climbs on (the search keeps the
best of all): climbing on from 8,000 to 20,000 gains a lineage 0.001-0.01,
while the basins two races end in differ by 0.01-0.03, so a longer budget buys
more by trying again than by climbing on. The second race climbs without the
gradient: the gradient wins most prompts, but on a few (a circle, some
squares) the lineages it speeds up early are not the ones that end best, and
the gradient-free race, which finds those, is the other try.

Nothing is scored twice (the scorer is deterministic), and a larger `--budget`
continues the same search: the halvings and restarts do not depend on it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from clipswarm_gcs.formation.params import SearchParams
from clipswarm_gcs.formation.render import Drawer
from clipswarm_gcs.formation.shapes import Shape
from clipswarm_gcs.formation.start import initial_population
from clipswarm_gcs.formation.types import CANVAS

if TYPE_CHECKING:
    from clipswarm_gcs.formation.slope import Slope

BUDGET = 8_000
"""Evaluations a search spends by default: a tenth of Algorithm 1 with Table 1 (80,000)."""
FIRST = 800
"""Formations in the first population (the paper's: 1,600): a tenth of the budget, as larger ones found
no better basins for what they cost."""
LINEAGES = 16
"""Best formations of the first population whose local searches race."""
BROOD = 128
"""Children scored per iteration (two scorer batches of 64), shared by the lineages alive."""
ROUND = 7
"""Iterations between two halvings of the lineages: with 16 lineages the last one is alone from iteration 29
(4,384 evaluations), so almost half the default budget climbs the best basin."""
STEPS = (0.5, 3.0)
"""Smallest and largest move per coordinate, canvas units (the paper's lim: 2), drawn log-uniformly."""
FEW = 0.3
"""Share of the children moved robot by robot that move two to four robots rather than one."""
WARP = 0.4
"""Share of the children bent by a smooth warp rather than moved robot by robot."""
WARP_RADII = (3.0, 30.0)
"""Smallest and largest radius of a warp's Gaussian falloff, canvas units, drawn log-uniformly."""
WARP_GAIN = 2.5
"""A warp's largest move at its centre, per coordinate, in steps."""
AFFINE = 0.15
"""Share of the children moved as a whole by an affine map (the rest are warped or moved robot by robot)."""
MERGES = (2, 4, 8, 16)
"""How many improving moves a merged child adds up."""
MERGED = 3
"""Merged children per lineage and iteration at most (the largest merges)."""
GRADIENT_STEPS = (0.5, 1.0, 2.0)
"""A lineage's gradient children: their largest robot move, as factors of the lineage's reach."""
REACH = 0.5
"""A new lineage's reach: the largest robot move of its middle gradient child, canvas units."""
SMALLEST_REACH = 0.25
"""Reach does not halve below this (canvas units: about a fifth of a pixel at 96 px). Finer gradient steps climb
onto pixel-sized peaks that no random move can leave: with 0.01, circle, square and hexagon runs ended 0.001-0.01
lower at 8,000 evaluations."""
EPOCH = BUDGET
"""Evaluations a race runs before the next starts; the second climbs without the gradient."""
RACES = 2
"""Races run one after the other; then the lineage of the best of them climbs on, with the gradient."""


class Race:
    """The lineages' best formations and scores, and what the last brood was, to learn from its scores."""

    name = "race"

    def __init__(self) -> None:
        self.best = np.empty((0, 0, 2))  # (lineages, m, 2) each lineage's best formation
        self.best_scores = np.empty(0)
        self.reach = np.empty(0)  # each lineage's gradient step, canvas units
        self.epoch = 0  # races run before this one
        self.finals: list[tuple[np.ndarray, float, float]] = []  # each race's best lineage: formation, score, reach
        self.iteration = 0  # of this epoch's race
        self.spent = 0  # evaluations this epoch's race has spent
        self.lineage = np.empty(0, int)  # the lineage each child of the last brood belongs to
        self.moves = np.empty((0, 0, 2))  # each child's move from its lineage's best; zero for merged ones
        self.merged = np.empty(0, bool)  # each child is a merge of moves, already counted
        self.step = np.empty(0)  # a gradient child's largest robot move; 0 for the others
        self.known: tuple[Shape, ...] = ()  # the scorer's drawings the first population started from

    def budget(self, params: SearchParams) -> int:
        return BUDGET

    def first_population(self, rng: np.random.Generator, params: SearchParams,
                         known: Sequence[Shape] = ()) -> np.ndarray:
        self.known = tuple(known)  # the next race starts from the same drawings
        return initial_population(rng, FIRST, params.robots, params.warm_start, self.known)

    def next_population(self, rng: np.random.Generator, params: SearchParams, population: np.ndarray,
                        scores: np.ndarray, on_contour: np.ndarray, drawer: Drawer, slope: Slope | None) -> np.ndarray:
        self.spent += len(population)
        if self.iteration == 0:
            top = np.argsort(-scores, kind="stable")[:LINEAGES]
            self.best, self.best_scores = population[top].copy(), scores[top].copy()
            self.reach = np.full(len(top), REACH)
            merged: list[tuple[int, np.ndarray]] = []
        else:
            self._adapt_reach(scores)
            merged = self._learn(population, scores)
            if self.iteration % ROUND == 0 and len(self.best) > 1:
                merged = self._halve(merged)
        if self.epoch < RACES and self.spent >= EPOCH:
            merged = []
            if self._end_race():
                return self.first_population(rng, params, self.known)
        self.iteration += 1
        children = self._brood(rng, merged)
        gradients = slope(self.best) if slope is not None and self.epoch != 1 else None
        if gradients is None:
            return children
        self.spent += slope.cost * len(self.best)
        return np.concatenate([children, self._follow(gradients)])

    def _end_race(self) -> bool:
        """Keep this race's best lineage; True if another race starts, else the best race's lineage climbs on."""
        k = int(np.argmax(self.best_scores))
        self.finals.append((self.best[k], self.best_scores[k], self.reach[k]))
        self.epoch, self.spent = self.epoch + 1, 0
        if self.epoch < RACES:
            self.iteration = 0
            return True
        best, score, reach = max(self.finals, key=lambda final: final[1])
        self.best, self.best_scores, self.reach = best[None], np.array([score]), np.array([reach])
        return False

    def _adapt_reach(self, scores: np.ndarray) -> None:
        """Each lineage's reach: its best gradient child's step if that beat the lineage's best (at most the largest
        random step: the gradient is a local slope), else half."""
        for k in range(len(self.best)):
            rows = np.flatnonzero((self.lineage == k) & (self.step > 0))
            if len(rows):
                top = rows[np.argmax(scores[rows])]
                won = scores[top] > self.best_scores[k]
                self.reach[k] = min(self.step[top], STEPS[1]) if won else max(self.reach[k] / 2, SMALLEST_REACH)

    def _learn(self, population: np.ndarray, scores: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """Each lineage's best from its children, and the merges of its improving moves."""
        merged = []
        for k in range(len(self.best)):
            rows = np.flatnonzero(self.lineage == k)
            if not len(rows):
                continue
            parent, parent_score = self.best[k].copy(), self.best_scores[k]
            better = rows[(scores[rows] > parent_score) & ~self.merged[rows]]
            merged += [(k, np.clip(parent + move, 0.0, CANVAS))
                       for move in merge(self.moves[better[np.argsort(-scores[better])]])]
            top = rows[np.argmax(scores[rows])]
            if scores[top] > parent_score:
                self.best[k], self.best_scores[k] = population[top], scores[top]
        return merged

    def _halve(self, merged: list[tuple[int, np.ndarray]]) -> list[tuple[int, np.ndarray]]:
        """Drop the worse half of the lineages (and their pending merges)."""
        keep = np.argsort(-self.best_scores, kind="stable")[: len(self.best) // 2]
        renumber = {int(old): new for new, old in enumerate(keep)}
        self.best, self.best_scores, self.reach = self.best[keep], self.best_scores[keep], self.reach[keep]
        return [(renumber[k], f) for k, f in merged if k in renumber]

    def _brood(self, rng: np.random.Generator, merged: list[tuple[int, np.ndarray]]) -> np.ndarray:
        """The merged children first, then moves of each lineage's best, the lineages in turn."""
        m = self.best.shape[1]
        count = BROOD - len(merged)
        lineage = np.arange(count) % len(self.best)
        step = np.exp(rng.uniform(*np.log(STEPS), count))
        few = rng.random(count) < FEW
        moved = np.zeros((count, m), bool)
        moved[np.arange(count), rng.integers(m, size=count)] = True
        for row in np.flatnonzero(few):
            moved[row, rng.choice(m, size=rng.integers(2, 5), replace=False)] = True
        parents = self.best[lineage]
        moves = rng.uniform(-1, 1, parents.shape) * step[:, None, None] * moved[..., None]
        whole = rng.random(count) < AFFINE
        bent = (rng.random(count) < WARP) & ~whole
        moves[bent] = warp(rng, parents[bent], WARP_GAIN * step[bent])
        moves[whole] = affine(rng, parents[whole], step[whole])
        children = np.clip(parents + moves, 0.0, CANVAS)
        out = np.concatenate([np.reshape([f for _, f in merged], (-1, m, 2)), children])
        self.lineage = np.concatenate([np.array([k for k, _ in merged], int), lineage])
        self.moves = np.concatenate([np.zeros((len(merged), m, 2)), children - parents])
        self.merged = np.concatenate([np.ones(len(merged), bool), np.zeros(count, bool)])
        self.step = np.zeros(len(out))
        return out

    def _follow(self, gradients: np.ndarray) -> np.ndarray:
        """Each lineage's gradient children (appended to the brood's bookkeeping): its best moved along its
        gradient, the largest robot move reach x each of `GRADIENT_STEPS`."""
        k, m, _ = self.best.shape
        unit = gradients / np.maximum(np.abs(gradients).max(axis=(1, 2), keepdims=True), 1e-12)
        step = self.reach[:, None] * np.array(GRADIENT_STEPS)[None]  # (k, steps)
        children = np.clip(self.best[:, None] + step[..., None, None] * unit[:, None], 0.0, CANVAS).reshape(-1, m, 2)
        lineage = np.repeat(np.arange(k), len(GRADIENT_STEPS))
        self.lineage = np.concatenate([self.lineage, lineage])
        self.moves = np.concatenate([self.moves, children - self.best[lineage]])
        self.merged = np.concatenate([self.merged, np.zeros(len(children), bool)])
        self.step = np.concatenate([self.step, step.ravel()])
        return children


def warp(rng: np.random.Generator, formations: np.ndarray, reach: np.ndarray) -> np.ndarray:
    """(k, m, 2) moves bending each formation smoothly: every robot moves by one vector, at most `reach` per
    coordinate, times a Gaussian of its distance to a centre robot (radius drawn log-uniformly from
    `WARP_RADII`), so near robots move together and far ones stay."""
    k, m, _ = formations.shape
    centre = formations[np.arange(k), rng.integers(m, size=k)]
    radius = np.exp(rng.uniform(*np.log(WARP_RADII), k))
    vector = rng.uniform(-1, 1, (k, 2)) * reach[:, None]
    falloff = np.exp(-((formations - centre[:, None]) ** 2).sum(-1) / (2 * radius[:, None] ** 2))
    return falloff[..., None] * vector[:, None]


def affine(rng: np.random.Generator, formations: np.ndarray, step: np.ndarray) -> np.ndarray:
    """(k, m, 2) moves mapping each formation about its centroid by I + U(-1, 1)^(2x2) x step / radius (radius:
    its robots' rms distance from the centroid, so a robot there moves by about a step), then shifting it by
    up to half a step per coordinate."""
    k = len(formations)
    centre = formations.mean(1, keepdims=True)
    radius = np.sqrt(((formations - centre) ** 2).sum(-1).mean(1))[:, None, None]
    change = rng.uniform(-1, 1, (k, 2, 2)) * step[:, None, None] / np.maximum(radius, 1e-9)
    shift = rng.uniform(-1, 1, (k, 1, 2)) * step[:, None, None] * 0.5
    return np.einsum("kij,kmj->kmi", change, formations - centre) + shift


def merge(moves: np.ndarray) -> list[np.ndarray]:
    """Improving moves (best first) added up: the sums after the `MERGES` counts (and after all of them, if
    more than one), the largest `MERGED`."""
    sums = np.cumsum(moves, axis=0)
    counts = [c for c in MERGES if c < len(moves)] + ([len(moves)] if len(moves) >= 2 else [])
    return [sums[c - 1] for c in counts][-MERGED:]


METHOD = Race
