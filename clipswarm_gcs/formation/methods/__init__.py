"""Search methods (`--method`): how the search turns one scored population into the next.

The search loop (`search.search`) is shared: it draws and scores every
population, keeps the best formation found, spends the evaluation budget and
reports progress. A method says what to score: its first population (from
`start.py`'s uniform formations and warm start), how each scored population
breeds the next, and how many evaluations it spends when the user sets no
budget. Each method is one module here and one name in `METHODS`, whose
`METHOD` is its class; `make_method` imports it only when asked for, so that an
unknown name fails before any model is loaded, and makes a fresh one for every
search, so that a method may remember what it has seen.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from clipswarm_gcs.errors import UserError

if TYPE_CHECKING:
    from collections.abc import Sequence

    from clipswarm_gcs.formation.params import SearchParams
    from clipswarm_gcs.formation.render import Drawer
    from clipswarm_gcs.formation.shapes import Shape
    from clipswarm_gcs.formation.slope import Slope

METHODS: dict[str, str] = {"paper": "clipswarm_gcs.formation.methods.paper",
                         "race": "clipswarm_gcs.formation.methods.race"}
"""Every search method by its `--method` name, and the module whose `METHOD` it is."""


@runtime_checkable
class SearchMethod(Protocol):
    """Says which formations a search scores: the first population, then each next one from the scored last."""

    name: str
    """Its `--method` name, as recorded in formation.json's params."""

    def budget(self, params: "SearchParams") -> int:
        """Evaluations a search spends when `params.budget` is None."""

    def first_population(self, rng: np.random.Generator, params: "SearchParams",
                         known: "Sequence[Shape]" = ()) -> np.ndarray:
        """Step 1: the (n, m, 2) formations scored first, all randomness from `rng`; `known` are the scorer's
        drawings of the shapes nearest the prompt, for the warm start (`start.initial_population`)."""

    def next_population(self, rng: np.random.Generator, params: "SearchParams", population: np.ndarray,
                        scores: np.ndarray, on_contour: np.ndarray, drawer: "Drawer",
                        slope: "Slope | None") -> np.ndarray:
        """(n, m, 2) formations scored `scores` (higher is better), with each robot's on-contour flag
        from its drawing (`drawer` draws as the scorer sees) -> the next (n', m, 2) population, all
        randomness from `rng`, inside the canvas; the loop then keeps its robots apart (`spread`), as it
        does the first population's. `slope` gives score gradients where the scorer has them (else
        None), and None where the budget cannot pay for them."""


def check_method(name: str) -> None:
    """An unknown `--method` is a user error naming the known ones."""
    if name not in METHODS:
        raise UserError(f"unknown search method {name!r}; use one of: {', '.join(METHODS)}")


def make_method(name: str) -> SearchMethod:
    """A fresh search method of the kind `--method NAME` names."""
    check_method(name)
    return import_module(METHODS[name]).METHOD()
