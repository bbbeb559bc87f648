"""Every pair of vehicles, on every watchdog tick: two nearer than `min_separation` are a fault.

The plan keeps its setpoints `min_separation + 2 * tracking_allowance` apart; whether the
vehicles themselves keep `min_separation` only telemetry tells (a vehicle pushed off its track,
one left to a PX4 mode, one whose link came back somewhere else). Positions arrive in each
vehicle's own NED (origin: its home) and are compared in the show frame.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from clipswarm_gcs.frames import ned_to_enu

APART_MARGIN_M = 0.5
"""A pair reported too close counts as apart again (to be reported anew) only this far beyond
min_separation, so that a hover's wander (PX4 SITL: 0.2-1 m) about the limit is one conflict."""


@dataclass(frozen=True)
class Conflict:
    """Two vehicles too close: the lower one first."""

    lower: int
    upper: int
    distance_m: float


class SeparationMonitor:
    """Finds pairs nearer than `min_separation` of which at least one is in the air.

    Each pair is reported once when it comes too close, and again only after it has been
    apart (by `min_separation + APART_MARGIN_M`) in between. Vehicles both on the ground are never
    a conflict.
    """

    def __init__(self, origins: Mapping[int, np.ndarray], min_separation: float) -> None:
        self.origins = {sid: np.asarray(o, float) for sid, o in origins.items()}
        self.min_separation = min_separation
        self._close: set[tuple[int, int]] = set()

    def check(self, sysids: Sequence[int], ned: np.ndarray, airborne: np.ndarray) -> list[Conflict]:
        """New conflicts among `sysids`, given their local NED positions (N, 3) and airborne flags (N,)."""
        if len(sysids) < 2:
            self._close.clear()
            return []
        enu = ned_to_enu(np.asarray(ned, float), np.array([self.origins[s] for s in sysids]))
        pairs = cKDTree(enu).query_pairs(self.min_separation + APART_MARGIN_M, output_type="ndarray")
        pairs = pairs[np.asarray(airborne, bool)[pairs].any(axis=1)]
        dist = np.linalg.norm(enu[pairs[:, 0]] - enu[pairs[:, 1]], axis=1)
        found = []
        close = set()
        for (i, j), d in zip(pairs.tolist(), dist.tolist()):
            key = (min(sysids[i], sysids[j]), max(sysids[i], sysids[j]))
            if key in self._close:
                close.add(key)  # not apart yet
            elif d < self.min_separation:
                close.add(key)
                lower, upper = (i, j) if enu[i, 2] <= enu[j, 2] else (j, i)
                found.append(Conflict(sysids[lower], sysids[upper], d))
        self._close = close
        return sorted(found, key=lambda c: c.distance_m)
