"""CLIPSwarm's search (Algorithm 1 of the paper): a Monte-Carlo, particle-filter-like search from a prompt to a formation.

The loop is shared by every search method (`methods`, `--method`): it scores
the method's first population (step 1), then draws and scores each population
(steps 3-4), keeps the best formation B any population held (step 5) and hands
the scored population to the method, which says what to score next (steps
6-11 for "paper"), until the evaluation budget is spent (`--budget`; by
default the method's own: the paper's is n x iterations). With a
differentiable scorer the method may also ask for score gradients (`slope`),
each counted as `slope.GRADIENT_COST` evaluations.

The canvas is the fixed square [0, CANVAS]^2 = [0, 100]^2 in canvas units
(`types.CANVAS`): random formations are uniform over it and every move is
clipped to it. All randomness comes from one `numpy.random.Generator` seeded by
`seed`, in a fixed order, and drawing and scoring are deterministic, so a seed
reproduces a run on the same machine.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from time import perf_counter

import numpy as np

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.formation.evaluate import Evaluator
from clipswarm_gcs.formation.methods import SearchMethod, make_method
from clipswarm_gcs.formation.params import SearchParams
from clipswarm_gcs.formation.scorers import Differentiable, Scorer
from clipswarm_gcs.formation.types import CANVAS, Formation


@dataclass(frozen=True)
class Iteration:
    """What one iteration (one scored population) found, handed to the progress callback."""

    iteration: int  # 1-based
    best_score: float  # the best score in this iteration's population
    best_positions: np.ndarray  # that formation, (m, 2) canvas units, a copy
    best_so_far: float  # B's score: the best of every iteration so far
    evaluations: int  # drawings scored so far, and gradients at `slope.GRADIENT_COST` each
    budget: int  # drawings the search scores in all
    seconds: float  # since the first drawing

    @property
    def last(self) -> bool:
        return self.evaluations >= self.budget

    @property
    def evals_per_second(self) -> float:
        return self.evaluations / self.seconds if self.seconds > 0 else 0.0


def spread(formations: np.ndarray, spacing: float, rounds: int = 30) -> np.ndarray:
    """Push apart, in place, robots closer than `spacing` x their formation's span.

    Drones need metres between them: the planner scales a formation to the
    show size and refuses it when two points land closer than the minimum
    separation, so the search keeps its formations flyable (an extension of
    Algorithm 1; spacing 0 is the paper). Each round moves both robots of a
    too-close pair apart by half the shortfall (and 1 % more, so that pushes
    settle); coincident robots separate along a fixed direction, so the result
    stays deterministic. A formation stops at its first round with no close
    pair.

    It runs after every breeding step, so a round is a few numpy expressions
    over all the formations still moving, not a loop over formations (a k-d
    tree each cost seconds a population of 1,600 x 70). With each formation's
    robots sorted along a slanted axis, a close pair is at most the gap apart
    along it, so the sweep compares each robot with the next `step` along the
    axis for step = 1, 2, ... up to the farthest that any of its robots can
    reach within the gap; formations sorted by that reach, each step is a
    slice. The axis is slanted because robots clipped to a canvas edge share an
    x or a y, and sorted along x or y all of them would be within reach.
    """
    n, m, _ = formations.shape
    if spacing <= 0 or m < 2:
        return formations
    tie = np.stack([np.cos(np.arange(m)), np.sin(np.arange(m))], axis=1)  # direction for coincident robots
    axis = np.array([np.cos(0.3), np.sin(0.3)])  # the sweep's, slanted
    active = np.arange(n)
    for _ in range(rounds):
        a = len(active)
        f = formations[active]  # (a, m, 2)
        order = np.argsort(f @ axis, axis=1)
        x, y = (np.take_along_axis(f[..., c], order, axis=1) for c in range(2))  # robots in order along the axis
        gap = spacing * np.maximum(np.ptp(x, axis=1), np.ptp(y, axis=1))  # (a,)
        along = x * axis[0] + y * axis[1]  # |along_i - along_j| <= |f_i - f_j|
        # steps each formation needs: how many robots after each lie within the gap along the axis (a bound:
        # the rows are offset into one sorted array, so a relative and an absolute slack cover the rounding)
        base = np.arange(a)[:, None] * (2 * np.abs(along).max() + 1)
        flat = (along + base).ravel()
        ahead = np.searchsorted(flat, flat + np.repeat(gap * (1 + 1e-9), m) + 1e-9 * (1 + np.abs(flat)))
        reach = (ahead.reshape(a, m) - np.arange(a * m).reshape(a, m) - 1).max(axis=1)
        rows = np.argsort(-reach, kind="stable")  # formations by reach, farthest first: each step is a prefix
        x, y, limit = x[rows], y[rows], (gap[rows] * (1 + 1e-9)) ** 2
        counts = np.searchsorted(-reach[rows], -np.arange(1, m), side="right")  # formations reaching each step
        b, t, k = [], [], []
        for step, c in enumerate(counts[counts > 0], start=1):
            dx, dy = x[:c, :-step] - x[:c, step:], y[:c, :-step] - y[:c, step:]
            rs, ts = np.nonzero(dx * dx + dy * dy < limit[:c, None])  # a superset of the close pairs
            b.append(rows[rs]), t.append(ts), k.append(np.full(len(ts), step))
        if not b:
            break
        b, t, k = np.concatenate(b), np.concatenate(t), np.concatenate(k)
        i, j = order[b, t], order[b, t + k]
        dx, dy = (f[..., c].ravel()[b * m + i] - f[..., c].ravel()[b * m + j] for c in range(2))  # f_i - f_j
        dist = np.sqrt(dx * dx + dy * dy)
        close = dist < gap[b]
        if not close.any():
            break
        b, i, j, dx, dy, dist = b[close], i[close], j[close], dx[close], dy[close], dist[close]
        unit = np.stack([dx, dy], axis=1) / np.maximum(dist, 1e-12)[:, None]
        same = dist <= 1e-12
        unit[same] = tie[i[same]] - tie[j[same]]
        push = 0.5 * ((gap[b] - dist) + 0.01 * gap[b])[:, None] * unit
        robot = np.concatenate([b * m + i, b * m + j])
        delta = np.stack([np.bincount(robot, np.concatenate([push[:, c], -push[:, c]]), a * m)
                          for c in range(2)], axis=-1).reshape(f.shape)
        moving = np.bincount(b, minlength=a) > 0
        active = active[moving]
        formations[active] = np.clip(f[moving] + delta[moving], 0.0, CANVAS)
    return formations


def check_prompt(prompt: str) -> None:
    """A prompt must say something: checked before any model is loaded."""
    if not prompt.strip():
        raise UserError("the prompt is empty; describe a shape, e.g. \"a diamond\"")


def search_budget(params: SearchParams, method: SearchMethod | None = None) -> int:
    """The evaluations a search with `params` spends: `params.budget`, or its method's own."""
    if params.budget is not None:
        return params.budget
    return (method or make_method(params.method)).budget(params)


def search(prompt: str, scorer: Scorer, params: SearchParams = SearchParams(), seed: int = 0,
           progress: Callable[[Iteration], None] | None = None) -> Formation:
    """Run the search with `params.method` and return the best formation any iteration found.

    The prompt is embedded once (`scorer.set_prompt`); `progress` is called
    after every iteration with its best formation and score, which also go to
    `history`. The last population is cut to what the budget has left.
    """
    check_prompt(prompt)
    method = make_method(params.method)
    budget = search_budget(params, method)
    scorer.set_prompt(prompt)
    rng = np.random.default_rng(seed)
    evaluate = Evaluator(scorer, params.contour, params.drawing, params.batch_size)
    slope = None
    if isinstance(scorer, Differentiable):
        from clipswarm_gcs.formation.slope import Slope  # torch, which such a scorer has loaded already

        slope = Slope(scorer, params.contour, params.drawing)
    known_shapes = getattr(scorer, "known_shapes", None)
    known = known_shapes(prompt) if known_shapes is not None and params.warm_start == "extended" else []
    population = spread(method.first_population(rng, params, known), params.spacing)
    history: list[float] = []
    best_score, best_positions = -np.inf, population[0]
    evaluations, start = 0, perf_counter()
    try:
        while True:
            population = population[: budget - evaluations]
            evaluated = evaluate(population)
            scores, on_contour = evaluated.scores, evaluated.on_contour
            evaluations += len(population)
            top = int(np.argmax(scores))
            score = float(scores[top])
            history.append(score)
            if score > best_score:
                best_score, best_positions = score, population[top].copy()
            if progress is not None:
                progress(Iteration(len(history), score, population[top].copy(), best_score, evaluations, budget,
                                   perf_counter() - start))
            if evaluations >= budget:
                break
            if slope is not None:
                slope.limit = budget - evaluations - 1  # one drawing at least is left to score
            population = method.next_population(rng, params, population, scores, on_contour, evaluate.drawer,
                                                    slope)
            population = spread(population, params.spacing)
            if slope is not None:
                evaluations += slope.take()
    finally:
        evaluate.close()
    return Formation(positions=best_positions, prompt=prompt, score=best_score, contour=params.contour,
                     scorer=scorer.id, seed=seed, params={**asdict(params), "budget": budget,
                                                          "evaluations": evaluations,
                                                          "warm_shapes": [k.name for k in known]},
                     history=history)
