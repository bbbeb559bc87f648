"""Algorithm 1, steps 3-4 over a population: draw every formation and score the drawings, on every core.

A scorer may say how it runs best in parallel (`Scorer.lanes`). A CPU scorer
runs as lanes, one a core: each lane draws and scores its own share of the
population, with torch on one thread in that lane (`lane_start`). Small
drawings make small convolutions, which torch's own threads split badly, and
drawing is plain Python and OpenCV on one core; as lanes both cores stay busy
with both. On the 2-core AMD EPYC (bundled model, 70 robots) the search loop
scores 1.07x as many hull drawings a second (579 against 542) and 1.2x as
many alpha ones (490 against 409) as with torch's two threads and the drawing
in a thread beside them (`scripts/bench_scorer.py`).

A scorer of one lane (a GPU, an IoU scorer, one core) is pipelined instead:
batch i+1 is drawn in a thread while batch i is scored, with two drawers taking
turns so that a batch's drawings stay valid while it is scored.

The split of a population into batches depends only on its size, the batch
size and the lane count, and each batch is scored alone, so a seed still
reproduces a search on the same machine.
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from types import TracebackType

import numpy as np

from clipswarm_gcs.formation.params import ContourKind, DrawingKind
from clipswarm_gcs.formation.render import Drawer
from clipswarm_gcs.formation.scorers import Scorer


@dataclass(frozen=True)
class Evaluated:
    """Each formation's score and which of its robots the drawn contour passes through."""

    scores: np.ndarray  # (n,)
    on_contour: np.ndarray  # (n, m) bool


class Evaluator:
    """Draws and scores populations for one scorer, contour and drawing; close it (or use `with`) when done."""

    def __init__(self, scorer: Scorer, contour: ContourKind, drawing: DrawingKind = "contour",
                 batch_size: int = 64, lanes: int | None = None) -> None:
        self.scorer, self.batch_size = scorer, batch_size
        self.lanes = max(1, lanes if lanes is not None else int(getattr(scorer, "lanes", 1)))
        self.drawers = tuple(Drawer(scorer.image_size, contour, drawing=drawing)
                             for _ in range(max(2, self.lanes)))
        start = getattr(scorer, "lane_start", None) if self.lanes > 1 else None
        self._pool = ThreadPoolExecutor(max_workers=self.lanes, thread_name_prefix="evaluate", initializer=start)

    @property
    def drawer(self) -> Drawer:
        """A drawer like the ones that draw the population: its geometry is the drawings'."""
        return self.drawers[0]

    def close(self) -> None:
        self._pool.shutdown()

    def __enter__(self) -> "Evaluator":
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 trace: TracebackType | None) -> None:
        self.close()

    def __call__(self, population: np.ndarray) -> Evaluated:
        """Scores and on-contour flags of (n, m, 2) formations."""
        n, m, _ = population.shape
        scores, on_contour = np.empty(n), np.empty((n, m), bool)
        if self.lanes > 1:
            self._in_lanes(population, scores, on_contour)
        else:
            self._pipelined(population, scores, on_contour)
        return Evaluated(scores, on_contour)

    def _in_lanes(self, population: np.ndarray, scores: np.ndarray, on_contour: np.ndarray) -> None:
        size = max(1, min(self.batch_size, -(-len(population) // self.lanes)))  # every lane gets work
        starts = range(0, len(population), size)

        def lane(k: int) -> None:
            for start in starts[k::self.lanes]:
                drawings = self.drawers[k].draw(population[start: start + size])
                scores[start: start + size] = self.scorer.score(drawings.images)
                on_contour[start: start + size] = drawings.on_contour

        for done in [self._pool.submit(lane, k) for k in range(min(self.lanes, len(starts)))]:
            done.result()

    def _pipelined(self, population: np.ndarray, scores: np.ndarray, on_contour: np.ndarray) -> None:
        starts = range(0, len(population), self.batch_size)
        if not starts:
            return

        def draw(j: int) -> Future:
            return self._pool.submit(self.drawers[j % 2].draw, population[starts[j]: starts[j] + self.batch_size])

        pending = draw(0)
        for j, start in enumerate(starts):
            drawings = pending.result()
            if j + 1 < len(starts):
                pending = draw(j + 1)
            stop = start + len(drawings.images)
            scores[start:stop] = self.scorer.score(drawings.images)
            on_contour[start:stop] = drawings.on_contour
