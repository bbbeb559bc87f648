"""A search's settings (`SearchParams`): what every method shares, and Algorithm 1's own, checked as given;
and what a search is run with beside them (`FindOptions`).

Its own module so that the search loop, the methods and the commands all read
one plain dataclass and none of them needs another's code to do so: the names
the drawing, contour and warm-start settings may take are defined here, and the
drawer and the warm start read them from here. The method's name is checked
where a method is made (`methods.check_method`), not here, so that this module
depends on no method. It imports nothing heavy, so the command line reads its
defaults without loading the search.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from clipswarm_gcs.errors import UserError

ContourKind = Literal["hull", "alpha"]
CONTOURS: tuple[str, ...] = ("hull", "alpha")
DrawingKind = Literal["contour", "lights"]
DRAWINGS: tuple[str, ...] = ("contour", "lights")
WarmStart = Literal["paper", "extended", "none"]
WARM_STARTS: tuple[str, ...] = ("paper", "extended", "none")


@dataclass(frozen=True)
class SearchParams:
    """A search's settings. Robots, contour, drawing, warm start, batch size, spacing and budget are every
    method's; population, iterations, best, sampled, interior, random and lim are Algorithm 1's (`--method
    paper`), and default to the paper's Table 1 (and its 50 iterations)."""

    robots: int = 70  # m
    iterations: int = 50  # it
    population: int = 1600  # n
    best: int = 40  # b
    sampled: int = 250  # k: drawn in proportion to score, then every robot moved
    interior: int = 5  # h: variants per best formation with only interior robots moved
    random: int = 230  # r: fresh uniform formations per iteration
    lim: float = 2.0  # largest move per coordinate, canvas units
    contour: ContourKind = "hull"  # "hull" (the paper) | "alpha" (arXiv 2403.13467)
    drawing: DrawingKind = "contour"  # what the scorer sees: "contour" (the paper) | "lights" (render.py)
    warm_start: WarmStart = "extended"  # seed iteration 1 with: "paper" | "extended" | "none" (start.py)
    method: str = "race"  # what each population is and how it breeds the next (methods/): "race" | "paper"
    batch_size: int = 64  # drawings per scorer call
    spacing: float = 0.0  # closest two robots may be, as a fraction of the formation's span (0: any)
    budget: int | None = None  # evaluations the search spends; None: the method's own (paper: n x iterations)

    def __post_init__(self) -> None:
        checks = [
            (self.robots >= 3, f"robots must be at least 3 to enclose a shape, got {self.robots}"),
            (self.iterations >= 1, f"iterations must be at least 1, got {self.iterations}"),
            (self.best >= 1, f"best must be at least 1, got {self.best}"),
            (min(self.sampled, self.interior, self.random) >= 0,
             "sampled, interior and random must not be negative"),
            (self.lim > 0, f"lim must be positive (canvas units), got {self.lim}"),
            (self.contour in CONTOURS, f"contour must be one of {', '.join(CONTOURS)}, got {self.contour!r}"),
            (self.drawing in DRAWINGS, f"drawing must be one of {', '.join(DRAWINGS)}, got {self.drawing!r}"),
            (self.batch_size >= 1, f"batch size must be at least 1, got {self.batch_size}"),
            (self.budget is None or self.budget >= 1, f"budget must be at least 1 evaluation, got {self.budget}"),
            (0 <= self.spacing < 1, f"spacing must be a fraction of the span in [0, 1), got {self.spacing}"),
            (self.warm_start in WARM_STARTS,
             f"warm start must be one of {', '.join(WARM_STARTS)}, got {self.warm_start!r}"),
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
class FindOptions:
    """What `find.find_formations` runs a search with beside its `SearchParams`: the scorer (`clip`,
    `precision`, `device`, as `scorers.make_scorer` takes them), the seed, and what is done with the
    formation found (`layout`, as `layout.check_layout` knows them). Their defaults are
    `find_formations`' and the command line's."""

    clip: str | None = None  # None: the bundled model
    precision: str = "auto"  # fp32 | bf16 | auto
    device: str | None = None  # None: cuda when present
    seed: int = 0
    layout: str = "outline"  # "outline" | "found"
