"""The one search entry of the commands: `formation`, `plan` and `fly` all search through `find_formations`.

It does, the same way for all three, what a search needs before it starts and
what it shows while it runs: every prompt and setting is checked and the robots
are checked against the vehicles (where a fleet is known) before any model is
loaded (Algorithm 1's settings given to another method are refused: they would
be ignored), the scorer is made with the precision and device asked for, and
each search shows one progress bar (evaluations spent of the budget, the best
score so far, evaluations per second, time left).
The scorer's resolved precision and device go into each formation's params,
beside the search method and warm start, and each formation gets its light colour
from the same scorer once its search is done (`colour.choose_colour`: at most one
batch of ten plain images, so it costs nothing beside the search). With
`layout="outline"` (`--layout`, the default) the robots are then re-placed evenly
along the contour found, polished with the scorer where it rates them lower
(`polish.choose_layout`: at most `polish.BUDGET` tries, a few seconds), and kept
only if the scorer agrees; one line says which was kept, on what scores and
after how many evaluations, and the params record it. Unless `contour` is given,
each prompt gets its own drawing (`contour_for`): a concave shape drawn as a
hull is a blob.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.formation.colour import choose_colour
from clipswarm_gcs.formation.layout import check_layout, search_spacing
from clipswarm_gcs.formation.methods import check_method
from clipswarm_gcs.formation.params import ContourKind, FindOptions, SearchParams
from clipswarm_gcs.formation.polish import KEEP_TOLERANCE, LayoutChoice, choose_layout
from clipswarm_gcs.formation.scorers import Scorer, make_scorer
from clipswarm_gcs.formation.search import Iteration, check_prompt, search, search_budget
from clipswarm_gcs.formation.shapes import SHAPES, shape_named_in
from clipswarm_gcs.formation.types import Formation


def find_formations(prompts: Sequence[str], console: Console, *, clip: str | None = FindOptions.clip,
                    precision: str = FindOptions.precision, device: str | None = FindOptions.device,
                    seed: int = FindOptions.seed, vehicles: int | None = None, fleet_name: str = "the fleet",
                    spacing: float = 0.0, layout: str = FindOptions.layout,
                    on_iteration: Callable[[Iteration], None] | None = None, **settings: Any) -> list[Formation]:
    """One formation per prompt, searched in order with one scorer.

    `clip`, `precision`, `device`, `seed` and `layout` are `FindOptions`' (their defaults too);
    `settings` are `SearchParams` fields (None: not given; `population` scales
    Table 1 as `SearchParams.scaled` does). With `vehicles` (a fleet's size)
    the formation has that many robots unless `robots` says fewer, and more is
    refused; `spacing` is the closest pair the planner can place. `layout`:
    "outline" re-places the robots along the contour found, "found" keeps the
    search's formation as it is.
    """
    for prompt in prompts:
        check_prompt(prompt)
    check_layout(layout)
    given = {k: v for k, v in settings.items() if v is not None}
    params = SearchParams.scaled(**{"robots": vehicles, **given, "spacing": spacing})
    check_method(params.method)
    check_method_settings(params.method, given)
    if vehicles is not None and params.robots > vehicles:
        raise UserError(f"--robots {params.robots} is more than the {vehicles} vehicles of {fleet_name}; "
                        f"ask for at most {vehicles} robots or use a larger fleet")
    with console.status(f"loading scorer {clip or 'bundled'} ..."):
        scorer = make_scorer(clip, precision, device)
    found = []
    for prompt in prompts:
        chosen = params if "contour" in given else replace(params, contour=contour_for(prompt, scorer))
        formation = search_live(prompt, scorer, chosen, seed, console, on_iteration)
        formation.params.update(precision=getattr(scorer, "precision", precision),
                                device=str(getattr(scorer, "device", "cpu")), layout=layout, layout_kept="found")
        if layout == "outline":
            choice = choose_layout(formation, scorer, search_spacing(formation))
            console.print(layout_line(choice))
            formation = choice.formation
            formation.params.update(layout_kept=choice.kept,
                                    layout_scores={"found": choice.search_score, "outline": choice.layout_score,
                                                   "even": choice.even_score},
                                    layout_polish_evaluations=choice.polish_evaluations)
        formation.colour = choose_colour(prompt, scorer)
        found.append(formation)
    return found


def contour_for(prompt: str, scorer: Scorer) -> ContourKind:
    """The drawing a prompt's search uses when none is given: the scorer's choice where it has one (the
    bundled model knows which of its shapes are convex), else the hull only for a convex shape the
    project knows by name, and the alpha shape, which follows concave outlines too, for everything else."""
    suggest = getattr(scorer, "suggested_contour", None)
    if suggest is not None:
        return suggest(prompt)
    name = shape_named_in(prompt)
    return "hull" if name is not None and SHAPES[name].convex else "alpha"


PAPER_SETTINGS = ("population", "iterations", "best", "sampled", "interior", "random", "lim")
"""The `SearchParams` fields that only `--method paper` reads (Table 1's n, it, b, k, h, r, lim)."""


def check_method_settings(method: str, given: dict[str, Any]) -> None:
    """Algorithm 1's settings given to another method would be ignored: one line saying so, before any model loads."""
    ignored = [name for name in PAPER_SETTINGS if name in given]
    if method != "paper" and ignored:
        flags = ", ".join(f"--{name}" for name in ignored)
        raise UserError(f"{flags} {'is a setting' if len(ignored) == 1 else 'are settings'} of --method paper, "
                        f"not of --method {method}; drop {'it' if len(ignored) == 1 else 'them'}, set the "
                        f"evaluations with --budget, or add --method paper")


def layout_line(choice: LayoutChoice) -> str:
    """One line: which layout was kept, on what (steady) scores after how many polish evaluations, or why the
    robots could not be re-placed."""
    if choice.layout_score is None:
        return f"layout: the found formation is kept: {choice.reason}"
    polish = (f"polished from {choice.even_score:.4f} in {choice.polish_evaluations} evaluations"
              if choice.polish_evaluations else "no polish")
    scores = f"{choice.layout_score:.4f} ({polish}) against the found formation's {choice.search_score:.4f}"
    if choice.kept == "outline":
        return f"layout: the robots evenly on the outline are kept: {scores} (within {KEEP_TOLERANCE})"
    return f"layout: the found formation is kept: the robots evenly on the outline score {scores}"


def search_live(prompt: str, scorer: Scorer, params: SearchParams, seed: int, console: Console,
                on_iteration: Callable[[Iteration], None] | None = None) -> Formation:
    """`search` with a progress bar on `console`; `on_iteration` sees every iteration too."""
    columns = (TextColumn("[bold]{task.description}"), BarColumn(),
               TextColumn("{task.completed:,.0f}/{task.total:,.0f} evals"), TextColumn("best {task.fields[best]:.4f}"),
               TextColumn("{task.fields[rate]:.0f} evals/s"), TimeElapsedColumn(), TextColumn("left"),
               TimeRemainingColumn())
    bar = Progress(*columns, console=console, transient=False)
    task = bar.add_task(prompt, total=search_budget(params), best=float("nan"), rate=0.0)

    def report(step: Iteration) -> None:
        bar.start()  # on the first report, so that a prompt the scorer rejects leaves no bar behind
        if on_iteration is not None:
            on_iteration(step)
        bar.update(task, total=step.budget, completed=step.evaluations, best=step.best_so_far,
                   rate=step.evals_per_second)

    try:
        return search(prompt, scorer, params, seed, progress=report)
    finally:
        if bar.live.is_started:
            bar.stop()
