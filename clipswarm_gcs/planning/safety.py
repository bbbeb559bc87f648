"""The safety check every plan passes before anything flies: vectorised over vehicles and samples.

It looks only at the sampled trajectories (positions and velocities in the show frame at a
fixed rate of at least 10 Hz), not at how the planner made them, and checks for every sample:

- separation: the distance between every pair of vehicles (a k-d tree per distinct sample),
  against `limits.checked_separation` (min_separation plus each vehicle's tracking allowance);
- speeds: horizontal, climb and descent, by finite differences of the positions;
- acceleration: finite differences of the velocities (magnitude);
- floor: no sideways motion below `min_altitude` (Skybrush's rule: take off and land vertically);
- ceiling: altitude at most `max_altitude`; geofence: inside the polygon, if one is set;
- keep-out columns, if given: vehicles lost in the air come down straight below where they were
  lost, so no vehicle comes within `checked_separation` horizontally of one at or below its
  altitude plus `checked_separation` (`in_keep_out`), until the lost vehicle must be on the
  ground (`column_ends`); from then on only a footprint around it on the ground stays
  (`on_footprint`). A vehicle that starts inside a column (it flew just below the lost one) may
  be there only until it first leaves it.

Finite differences average over a sample interval, so they never exceed the true extremes of
a smooth trajectory; a small relative tolerance absorbs rounding. Each violation names the
vehicles, the time of its worst value and that value.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from clipswarm_gcs.fleet_file import Limits
from clipswarm_gcs.polygon import distance_to_polygon, points_in_polygon

REL_TOL = 1e-6
"""Relative slack on every limit, for floating-point rounding."""
RESOLUTION = 1e-4
"""Rounding of the stored samples (m, m/s): a finite difference over dt may be off by about RESOLUTION / dt."""
SIDEWAYS_SPEED = 0.05
"""Horizontal speed (m/s) that counts as sideways motion below the floor."""

KINDS = {  # kind -> (what is measured, unit, how the value compares with the limit when broken)
    "separation": ("pair distance", "m", "<"),
    "speed_xy": ("horizontal speed", "m/s", ">"),
    "speed_up": ("climb speed", "m/s", ">"),
    "speed_down": ("descent speed", "m/s", ">"),
    "acceleration": ("acceleration", "m/s^2", ">"),
    "floor": ("altitude while moving sideways", "m", "<"),
    "ceiling": ("altitude", "m", ">"),
    "geofence": ("distance outside the geofence", "m", ">"),
    "keep_out": ("horizontal distance to a lost vehicle's column", "m", "<"),
    "footprint": ("horizontal distance to a lost vehicle on the ground", "m", "<"),
}

LOST_FAILSAFE_S = 6.0
"""Seconds a lost vehicle may still hold where it was before it starts down: PX4 takes setpoints older
than COM_OF_LOSS_T (1 s) as a loss, then holds COM_FAIL_ACT_T (5 s) before its land failsafe acts
(defaults; the link was lost before the ground station gave up on it, so counted from the re-plan
this is on the safe side). It needs COM_OBL_RC_ACT set to land: PX4's default, position mode,
hovers on until the battery fails."""
LOST_DESCENT_M_S = 0.7
"""Slowest descent (m/s) of a lost vehicle that lands: PX4's MPC_LAND_SPEED default, what its landing
slows to near the ground (it comes down at MPC_Z_V_AUTO_DN, 1 m/s, higher up)."""
LOST_MARGIN_S = 10.0
"""Seconds added to that, for a slower descent (wind, a weak battery) and landing detection."""


@dataclass
class Violation:
    """One broken limit: who, when (worst, first, last sample time) and how badly."""

    kind: str
    vehicles: list[int]
    t: float
    value: float
    limit: float
    t_first: float
    t_last: float

    def describe(self, names: list[str] | None = None) -> str:
        who = " & ".join(names[i] if names else f"#{i}" for i in self.vehicles)
        what, unit, rel = KINDS[self.kind]
        return (f"{who}: {what} {self.value:.2f} {unit} {rel} limit {self.limit:.2f} at t={self.t:.1f} s "
                f"(between {self.t_first:.1f} and {self.t_last:.1f} s)")


@dataclass
class SafetyReport:
    """What the check measured over the whole plan, and every limit that was broken."""

    sample_hz: float
    duration: float
    vehicles: int
    limits: dict[str, Any]
    checked_separation: float  # what separation was checked against: min_separation + 2 * tracking_allowance
    min_distance: float
    min_distance_t: float
    min_distance_pair: list[int]
    max_speed_xy: float
    max_speed_up: float
    max_speed_down: float
    max_acceleration: float
    max_altitude: float
    violations: list[Violation] = field(default_factory=list)
    closest: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (T,) closest pair distance per sample

    @property
    def ok(self) -> bool:
        return not self.violations

    def worst(self, kind: str) -> Violation | None:
        found = [v for v in self.violations if v.kind == kind]
        if not found:
            return None
        return min(found, key=lambda v: v.value) if kind == "separation" else max(found, key=lambda v: v.value)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON (no distance at all, as for a single vehicle, is null)."""
        d = asdict(self)
        d["closest"] = [round(c, 4) if np.isfinite(c) else None for c in self.closest.tolist()]
        d["min_distance"] = self.min_distance if np.isfinite(self.min_distance) else None
        d["ok"] = self.ok
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "SafetyReport":
        d = {k: v for k, v in d.items() if k != "ok"}
        d["violations"] = [Violation(**v) for v in d.get("violations", [])]
        d["closest"] = np.array([np.inf if c is None else c for c in d.get("closest", [])], float)
        d["min_distance"] = np.inf if d.get("min_distance") is None else d["min_distance"]
        d.setdefault("checked_separation", d["limits"]["min_separation"])  # plans checked before the allowance
        return cls(**d)


def _per_vehicle(kind: str, mask: np.ndarray, values: np.ndarray, times: np.ndarray, limit: float,
                 worst_is_min: bool = False) -> list[Violation]:
    """One violation per vehicle column of `mask` (S, N) that has any True."""
    out = []
    for i in np.flatnonzero(mask.any(axis=0)):
        rows = np.flatnonzero(mask[:, i])
        vals = values[rows, i]
        k = rows[np.argmin(vals) if worst_is_min else np.argmax(vals)]
        out.append(Violation(kind, [int(i)], float(times[k]), float(values[k, i]), float(limit),
                             float(times[rows[0]]), float(times[rows[-1]])))
    return out


def _separation(positions: np.ndarray, times: np.ndarray, min_sep: float):
    """Closest pair distance per sample, and one violation per pair that came nearer than `min_sep`."""
    closest = np.full(len(times), np.inf)
    best = (np.inf, 0.0, [0, 0])
    pairs: dict[tuple[int, int], list[float]] = {}  # (i, j) -> [worst d, t worst, t first, t last]
    threshold = min_sep * (1 - REL_TOL) - 2 * RESOLUTION
    prev, hits, hit_dist = -1, np.zeros((0, 2), int), np.zeros(0)
    for k, frame in enumerate(positions):
        if prev >= 0 and np.array_equal(frame, positions[prev]):
            closest[k] = closest[prev]  # nothing moved: same distances as the last distinct sample
        else:
            tree = cKDTree(frame, balanced_tree=False, compact_nodes=False)
            # The closest pair moves little between samples: bound the search near the last one,
            # and search unbounded only if that finds nobody (exact either way).
            bound = 1.5 * closest[prev] if prev >= 0 else np.inf
            dist, idx = tree.query(frame, k=2, distance_upper_bound=bound)
            if not np.isfinite(dist[:, 1]).any():
                dist, idx = tree.query(frame, k=2)
            prev = k
            i = int(np.argmin(dist[:, 1]))
            closest[k] = dist[i, 1]
            if closest[k] < best[0]:
                best = (float(closest[k]), float(times[k]), sorted([i, int(idx[i, 1])]))
            hits = tree.query_pairs(threshold, output_type="ndarray") if closest[k] < threshold else hits[:0]
            hit_dist = np.linalg.norm(frame[hits[:, 0]] - frame[hits[:, 1]], axis=1)
        for (i, j), d in zip(hits.tolist(), hit_dist.tolist()):
            rec = pairs.setdefault((i, j), [d, times[k], times[k], times[k]])
            if d < rec[0]:
                rec[0], rec[1] = d, times[k]
            rec[3] = times[k]
    violations = [Violation("separation", [i, j], float(t), float(d), min_sep, float(t0), float(t1))
                  for (i, j), (d, t, t0, t1) in sorted(pairs.items(), key=lambda kv: kv[1][0])]
    return closest, best, violations


def column_distance(points: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """(..., D) horizontal distance of `points` (..., 3) from the vertical line through each of `columns` (D, 3)."""
    return np.linalg.norm(points[..., None, :2] - np.asarray(columns, float).reshape(-1, 3)[:, :2], axis=-1)


def in_keep_out(points: np.ndarray, columns: np.ndarray, limits: Limits) -> tuple[np.ndarray, np.ndarray]:
    """Which `points` (..., 3) lie in which keep-out column (D, 3), and their horizontal distance to it:
    two (..., D) arrays. A column stands on the ground below a lost vehicle's position, within
    `checked_separation` of it horizontally, up to `checked_separation` above it (it is coming down)."""
    columns = np.asarray(columns, float).reshape(-1, 3)
    across = column_distance(points, columns)
    below = points[..., None, 2] <= columns[:, 2] + limits.checked_separation
    return (across < limits.checked_separation * (1 - REL_TOL) - 2 * RESOLUTION) & below, across


def column_ends(columns: np.ndarray) -> np.ndarray:
    """(D,) plan times (s from the re-plan) after which each lost vehicle at `columns` (D, 3) must be on the
    ground: it holds `LOST_FAILSAFE_S`, then lands from its altitude no slower than `LOST_DESCENT_M_S`,
    plus `LOST_MARGIN_S`. A column stands only until then."""
    altitude = np.maximum(np.asarray(columns, float).reshape(-1, 3)[:, 2], 0.0)
    return LOST_FAILSAFE_S + altitude / LOST_DESCENT_M_S + LOST_MARGIN_S


def footprint(limits: Limits) -> float:
    """Radius and height (m) kept clear around a lost vehicle standing on the ground: min_separation plus
    one tracking allowance, the moving vehicle's (the one on the ground follows no setpoint). Homes are
    `checked_separation` apart and a vehicle flies sideways only above `min_altitude`, so a lost vehicle
    that came down near its home is no danger to the others landing at theirs."""
    return limits.min_separation + limits.tracking_allowance


def on_footprint(points: np.ndarray, columns: np.ndarray, limits: Limits) -> tuple[np.ndarray, np.ndarray]:
    """Which `points` (..., 3) are within the ground footprint (`footprint`) of which lost vehicle
    (D, 3), once down below where it was lost, and their horizontal distance to it: two (..., D) arrays."""
    across = column_distance(points, columns)
    near = footprint(limits) * (1 - REL_TOL) - 2 * RESOLUTION
    return (across < near) & (points[..., None, 2] <= near), across


def _keep_out(positions: np.ndarray, times: np.ndarray, columns: np.ndarray, limits: Limits) -> list[Violation]:
    """One violation per vehicle and column it is inside while the column stands (`column_ends`), but for
    the stretch before it first leaves a column it started in (it was flying just below the vehicle
    that was lost); and one per vehicle and lost vehicle whose footprint it enters after that."""
    inside, across = in_keep_out(positions, columns, limits)  # (T, N, D)
    ends = column_ends(columns)
    standing = times[:, None, None] <= ends[None, None, :]
    inside &= standing
    n_t = len(positions)
    first_out = np.where((~inside).any(axis=0), np.argmax(~inside, axis=0), n_t)  # (N, D)
    leaving = (np.arange(n_t)[:, None, None] < first_out) & (first_out < n_t)
    broken = inside & ~leaving
    grounded = np.zeros_like(inside)
    down = int(np.searchsorted(times, ends.min(), side="right"))  # the first sample a column is gone
    grounded[down:] = on_footprint(positions[down:], columns, limits)[0] & ~standing[down:]
    return [v for d in range(inside.shape[2])
            for kind, mask, limit in (("keep_out", broken, limits.checked_separation),
                                      ("footprint", grounded, footprint(limits)))
            for v in _per_vehicle(kind, mask[..., d], across[..., d], times, limit, worst_is_min=True)]


def check(positions: np.ndarray, velocities: np.ndarray, sample_hz: float, limits: Limits,
          keep_out: np.ndarray | None = None) -> SafetyReport:
    """Check sampled trajectories (T, N, 3) (show frame, sample k at k / sample_hz) against `limits`,
    and, if given, against the keep-out columns below the vehicles lost at `keep_out` (D, 3)."""
    if sample_hz < 10:
        raise ValueError(f"the safety check needs samples at 10 Hz or more, got {sample_hz} Hz")
    n_t, n = positions.shape[:2]
    dt = 1.0 / sample_hz
    times = np.arange(n_t) * dt
    mid = times[:-1] + dt / 2
    violations: list[Violation] = []

    closest, (d_min, d_t, d_pair), sep = _separation(positions, times, limits.checked_separation)
    violations += sep

    step = np.diff(positions, axis=0) / dt  # (T-1, N, 3): mean velocity over each interval
    speed_xy = np.linalg.norm(step[..., :2], axis=-1)
    up, down = step[..., 2], -step[..., 2]
    accel = np.linalg.norm(np.diff(velocities, axis=0), axis=-1) / dt
    z = positions[..., 2]
    slack = 2 * RESOLUTION / dt  # two rounded samples per difference, up to three components
    for kind, values, limit, t, tol in (("speed_xy", speed_xy, limits.max_speed_xy, mid, slack),
                                        ("speed_up", up, limits.max_speed_up, mid, slack),
                                        ("speed_down", down, limits.max_speed_down, mid, slack),
                                        ("acceleration", accel, limits.max_acceleration, mid, slack),
                                        ("ceiling", z, limits.max_altitude, times, RESOLUTION)):
        violations += _per_vehicle(kind, values > limit * (1 + REL_TOL) + tol, values, t, limit)
    low = np.maximum(z[:-1], z[1:]) < limits.min_altitude
    violations += _per_vehicle("floor", low & (speed_xy > SIDEWAYS_SPEED), np.minimum(z[:-1], z[1:]), mid,
                               limits.min_altitude, worst_is_min=True)
    if limits.geofence is not None:
        fence = np.asarray(limits.geofence, float)
        outside = ~points_in_polygon(positions[..., :2], fence)
        out_by = np.zeros(outside.shape)
        out_by[outside] = distance_to_polygon(positions[..., :2][outside], fence)
        violations += _per_vehicle("geofence", outside, out_by, times, 0.0)
    if keep_out is not None and len(keep_out):
        violations += _keep_out(positions, times, keep_out, limits)

    def peak(a: np.ndarray) -> float:
        return float(a.max()) if a.size else 0.0

    return SafetyReport(
        sample_hz=sample_hz, duration=float(times[-1]) if n_t else 0.0, vehicles=n,
        limits=limits.model_dump(mode="json"), checked_separation=limits.checked_separation,
        min_distance=d_min, min_distance_t=d_t, min_distance_pair=d_pair,
        max_speed_xy=peak(speed_xy), max_speed_up=max(peak(up), 0.0), max_speed_down=max(peak(down), 0.0),
        max_acceleration=peak(accel), max_altitude=peak(z), violations=violations, closest=closest)
