"""The search on a terminal: one progress bar (iteration, best score, evaluations per second).

`formation`, `plan` and `fly` all search a prompt; this is the one place that
shows it, so that every command reports a search the same way.
"""

from __future__ import annotations

from collections.abc import Callable

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from clipswarm_gcs.formation.scorers import Scorer
from clipswarm_gcs.formation.search import Iteration, SearchParams, search
from clipswarm_gcs.formation.types import Formation


def search_live(prompt: str, scorer: Scorer, params: SearchParams, seed: int, console: Console,
                on_iteration: Callable[[Iteration], None] | None = None) -> Formation:
    """`search` with a progress bar on `console`; `on_iteration` sees every iteration too."""
    columns = (TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("it {task.completed}/{task.total}"),
               TextColumn("best {task.fields[best]:.4f}"), TextColumn("{task.fields[rate]:.0f} evals/s"),
               TimeElapsedColumn(), TimeRemainingColumn())
    bar = Progress(*columns, console=console, transient=False)
    task = bar.add_task(prompt, total=params.iterations, best=float("nan"), rate=0.0)

    def report(step: Iteration) -> None:
        bar.start()  # on the first report, so that a prompt the scorer rejects leaves no bar behind
        if on_iteration is not None:
            on_iteration(step)
        bar.update(task, completed=step.iteration, best=step.best_score, rate=step.evals_per_second)

    try:
        return search(prompt, scorer, params, seed, progress=report)
    finally:
        if bar.live.is_started:
            bar.stop()
