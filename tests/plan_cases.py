"""Shared builders for the planner tests: small fleets and formations made by hand."""

from __future__ import annotations

import numpy as np

from clipswarm_gcs.fleet_file import FleetConfig
from clipswarm_gcs.formation.types import Formation
from clipswarm_gcs.sitl.section import grid_fleet

CORNERS = np.array([(50, 90), (90, 50), (50, 10), (10, 50), (50, 90)], float)


def diamond(m: int, prompt: str = "a diamond") -> Formation:
    """m points evenly spread along a diamond's outline, canvas units."""
    s = np.linspace(0, 4, m, endpoint=False)
    k = s.astype(int)
    pts = CORNERS[k] + (s - k)[:, None] * (CORNERS[k + 1] - CORNERS[k])
    return Formation(positions=pts, prompt=prompt, score=0.5, scorer="test")


def jittered_grid(m: int, seed: int = 0) -> Formation:
    """m points of a square grid over the canvas, jittered: a dense formation."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(m)))
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:m].astype(float)
    pts = (g + 0.5) * (100 / side) + rng.uniform(-0.1, 0.1, (m, 2)) * (100 / side)
    return Formation(positions=pts, prompt="a grid", score=0.5, scorer="test")


def fleet(count: int, **show) -> FleetConfig:
    return grid_fleet(count, show=show) if show else grid_fleet(count)
