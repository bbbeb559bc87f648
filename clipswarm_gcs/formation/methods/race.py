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
   log-uniformly from `STEPS`. A child that beats its lineage's best replaces it.
3. The single-robot moves that beat their parent are merged: their moves
   together, best first, robots not moved twice (2, 4, 8 or 16 of them; the
   largest three such merges), are scored in the next iteration. Small gains of
   distant robots mostly add up, and one merged child is one evaluation.
4. Every `ROUND` iterations the worse half of the lineages is dropped, until
   one is left, which climbs on until the budget is spent.

Nothing is scored twice (the scorer is deterministic), and a larger `--budget`
continues the same search: the halvings do not depend on it.
"""

from __future__ import annotations

import numpy as np

from clipswarm_gcs.formation.params import SearchParams
from clipswarm_gcs.formation.render import Drawer
from clipswarm_gcs.formation.start import initial_population
from clipswarm_gcs.formation.types import CANVAS

BUDGET = 8_000
"""Evaluations a search spends by default: a tenth of Algorithm 1 with Table 1 (80,000)."""
FIRST = 1_200
"""Formations in the first population (the paper's: 1,600)."""
LINEAGES = 8
"""Best formations of the first population whose local searches race."""
BROOD = 128
"""Children scored per iteration (two scorer batches of 64), shared by the lineages alive."""
ROUND = 12
"""Iterations between two halvings of the lineages: with 8 lineages the last one is alone from iteration 37."""
STEPS = (0.5, 3.0)
"""Smallest and largest move per coordinate, canvas units (the paper's lim: 2), drawn log-uniformly."""
FEW = 0.3
"""Share of the children with two to four robots moved rather than one."""
MERGES = (2, 4, 8, 16)
"""How many improving single-robot moves a merged child takes together."""
MERGED = 3
"""Merged children per lineage and iteration at most (the largest merges)."""


class Race:
    """The lineages' best formations and scores, and what the last brood was, to learn from its scores."""

    name = "race"

    def __init__(self) -> None:
        self.best = np.empty((0, 0, 2))  # (lineages, m, 2) each lineage's best formation
        self.best_scores = np.empty(0)
        self.iteration = 0
        self.lineage = np.empty(0, int)  # the lineage each child of the last brood belongs to
        self.moves = np.empty((0, 0, 2))  # each child's move from its lineage's best; zero for merged ones
        self.single = np.empty(0, bool)  # each child moved one robot

    def budget(self, params: SearchParams) -> int:
        return BUDGET

    def first_population(self, rng: np.random.Generator, params: SearchParams) -> np.ndarray:
        return initial_population(rng, FIRST, params.robots, params.warm_start)

    def next_population(self, rng: np.random.Generator, params: SearchParams, population: np.ndarray,
                        scores: np.ndarray, on_contour: np.ndarray, drawer: Drawer) -> np.ndarray:
        if self.iteration == 0:
            top = np.argsort(-scores, kind="stable")[:LINEAGES]
            self.best, self.best_scores = population[top].copy(), scores[top].copy()
            merged: list[tuple[int, np.ndarray]] = []
        else:
            merged = self._learn(population, scores)
            if self.iteration % ROUND == 0 and len(self.best) > 1:
                merged = self._halve(merged)
        self.iteration += 1
        return self._brood(rng, merged)

    def _learn(self, population: np.ndarray, scores: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """Each lineage's best from its children, and the merges of its improving single-robot moves."""
        merged = []
        for k in range(len(self.best)):
            rows = np.flatnonzero(self.lineage == k)
            if not len(rows):
                continue
            parent, parent_score = self.best[k].copy(), self.best_scores[k]
            better = rows[(scores[rows] > parent_score) & self.single[rows]]
            merged += [(k, parent + move) for move in merge(self.moves[better[np.argsort(-scores[better])]])]
            top = rows[np.argmax(scores[rows])]
            if scores[top] > parent_score:
                self.best[k], self.best_scores[k] = population[top], scores[top]
        return merged

    def _halve(self, merged: list[tuple[int, np.ndarray]]) -> list[tuple[int, np.ndarray]]:
        """Drop the worse half of the lineages (and their pending merges)."""
        keep = np.argsort(-self.best_scores, kind="stable")[: len(self.best) // 2]
        renumber = {int(old): new for new, old in enumerate(keep)}
        self.best, self.best_scores = self.best[keep], self.best_scores[keep]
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
        children = np.clip(parents + rng.uniform(-1, 1, parents.shape) * step[:, None, None] * moved[..., None],
                           0.0, CANVAS)
        out = np.concatenate([np.reshape([f for _, f in merged], (-1, m, 2)), children])
        self.lineage = np.concatenate([np.array([k for k, _ in merged], int), lineage])
        self.moves = np.concatenate([np.zeros((len(merged), m, 2)), children - parents])
        self.single = np.concatenate([np.zeros(len(merged), bool), ~few])
        return out


def merge(moves: np.ndarray) -> list[np.ndarray]:
    """Improving single-robot moves (best first) added up, skipping any that moves a robot already moved: the
    sums after the `MERGES` counts reached (and after all of them), the largest `MERGED`."""
    total, used, sums = np.zeros(moves.shape[1:]), np.zeros(moves.shape[1], bool), []
    taken = 0
    for move in moves:
        robots = np.abs(move).sum(axis=1) > 0
        if (used & robots).any():
            continue
        total, used, taken = total + move, used | robots, taken + 1
        if taken in MERGES:
            sums.append(total)
    if taken >= 2 and taken not in MERGES:
        sums.append(total)
    return sums[-MERGED:]


METHOD = Race
