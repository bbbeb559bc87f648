"""Re-forming the show after drop-outs, as the fleet manager sees it: what it asks, what it gets.

The manager knows where everyone is; the planner knows the show's formations and how to lay them
out again. Between them travel these two plain records, through a `Reformer` the caller gives
the manager (the application wires the planner's `reform` into it), so that `fleet/` flies any
re-planned path without knowing how it was made.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from clipswarm_gcs.fleet.stream import FlightPath


@dataclass(frozen=True)
class ReformRequest:
    plan_t: float
    """Where on the path flown so far the show stopped (its plan time)."""
    flying: list[int]
    """The sysids still in the show."""
    positions: np.ndarray
    """(len(flying), 3) where they are held now, show frame (m); rows as `flying`."""
    dropped: dict[int, np.ndarray]
    """Every vehicle out of the show that may still be in the air: where it was last seen, show frame."""


@dataclass(frozen=True)
class ReformResult:
    path: FlightPath | None
    """The show from here for the vehicles left; None: it cannot go on (`reason` says why)."""
    reason: str = ""
    plan: dict[str, Any] | None = None
    """The new plan as the record keeps it (`Plan.to_dict()`)."""
    detail: dict[str, Any] = field(default_factory=dict)
    """What the record says of it: planning seconds, formations kept, the new assignment."""


Reformer = Callable[[ReformRequest], ReformResult]
