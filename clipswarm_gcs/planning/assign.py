"""Which vehicle flies to which target point.

`sum` (default) minimises the total squared distance: the assignment under which straight,
synchronised moves cannot collide (CAPT, Turpin et al. 2014) when starts and goals are spread
enough. `bottleneck` first minimises the longest single flight, then the total squared distance
among the assignments that reach that longest flight; the safety check then decides whether it
needs layers. Vehicles beyond the targets' number stay where they are (-1).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csr_array
from scipy.sparse.csgraph import maximum_bipartite_matching
from scipy.spatial.distance import cdist

from clipswarm_gcs.errors import UserError

Method = Literal["sum", "bottleneck"]
METHODS: tuple[str, ...] = ("sum", "bottleneck")


def assign(starts: np.ndarray, goals: np.ndarray, method: Method = "sum") -> np.ndarray:
    """(N,) index of the goal each start goes to, -1 for starts left out; every goal gets one start."""
    n, m = len(starts), len(goals)
    if n < m:
        raise UserError(f"the fleet has {n} vehicles but the formation needs {m}; add vehicles to the "
                        "fleet file or use a formation with fewer robots")
    if method not in METHODS:
        raise UserError(f"unknown assignment method {method!r}; use one of {', '.join(METHODS)}")
    dist = cdist(starts, goals)
    cost = dist**2
    if method == "bottleneck" and m > 0:
        limit = bottleneck_distance(dist)
        # Forbidden pairs cost more than any whole assignment of allowed ones.
        cost = np.where(dist <= limit, cost, m * cost.max() + 1.0)
    rows, cols = linear_sum_assignment(cost)
    out = np.full(n, -1, dtype=int)
    out[rows] = cols
    return out


def bottleneck_distance(dist: np.ndarray) -> float:
    """The smallest d such that every goal (column) can get its own start (row) within d."""
    n, m = dist.shape
    values = np.unique(dist)
    # No assignment beats the farthest goal's nearest start (nor, when n == m, the reverse).
    floor = dist.min(axis=0).max() if n > m else max(dist.min(axis=0).max(), dist.min(axis=1).max())
    lo, hi = int(np.searchsorted(values, floor)), len(values) - 1
    while lo < hi:
        mid = (lo + hi) // 2
        graph = csr_array((dist.T <= values[mid]).astype(np.int8))
        if (maximum_bipartite_matching(graph, perm_type="column") >= 0).all():
            hi = mid
        else:
            lo = mid + 1
    return float(values[lo])
