"""Jerk-limited, synchronised moves of many vehicles, timed by ruckig and sampled in numpy.

A `Motion` is one phase for the whole fleet: every vehicle is `base + sum_k s_k(t) * axis_k`,
each `s_k` a scalar ruckig profile (piecewise constant jerk). Three kinds are built here:

- `capt_move`: every vehicle on its straight line with ONE common profile beta(t) in [0, 1],
  scaled so that the vehicle with the longest move respects the limits (CAPT): all arrive
  together, and the relative motion of any pair is a straight line (checkable exactly).
- `line_moves`: each vehicle its own ruckig profile along its line (for vertical takeoffs,
  landings and layer changes), computed once to find the slowest, then again with ruckig's
  `minimum_duration` set to it so that all arrive together. A vehicle that starts moving
  (re-planning in flight) gets a 3-axis profile from its current velocity instead.
- `brake`: everyone stops along its velocity, one common profile (re-planning in flight).
- `hold`: nobody moves.

Phase durations are rounded up to the sample grid, so phase boundaries are samples.
Profiles are read out of ruckig once (phase times, jerks and start states) and evaluated
for all vehicles and sample times at once, which keeps 1000 vehicles cheap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from ruckig import InputParameter, Result, Ruckig, Trajectory

from clipswarm_gcs.fleet_file import Limits

_EPS = 1e-9


@dataclass(frozen=True)
class Profiles:
    """R scalar motions, each a list of constant-jerk pieces: (start time, p, v, a, jerk)."""

    t0: np.ndarray  # (R, K) piece start times, +inf for padding
    p: np.ndarray  # (R, K)
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray

    @classmethod
    def from_pieces(cls, rows: list[list[tuple[float, float, float, float, float]]]) -> "Profiles":
        k = max(len(r) for r in rows)
        arr = np.zeros((5, len(rows), k))
        arr[0] = np.inf
        for i, row in enumerate(rows):
            arr[:, i, : len(row)] = np.asarray(row).T
        return cls(*arr)

    def evaluate(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (S, R) at times `tau` (S,)."""
        idx = np.maximum((self.t0[None, :, :] <= tau[:, None, None]).sum(-1) - 1, 0)  # (S, R)
        rows = np.arange(self.t0.shape[0])[None, :]
        dt = tau[:, None] - self.t0[rows, idx]
        p, v, a, j = self.p[rows, idx], self.v[rows, idx], self.a[rows, idx], self.j[rows, idx]
        return p + dt * (v + dt * (a / 2 + dt * j / 6)), v + dt * (a + dt * j / 2)


@dataclass(frozen=True)
class Motion:
    """n vehicles during one phase: position(t) = base + sum_k s_k(t) * axis_k, for t in [0, duration]."""

    duration: float
    base: np.ndarray  # (n, 3)
    terms: tuple[tuple[Profiles, np.ndarray], ...] = ()  # (profiles with 1 or n rows, axis (n, 3))

    def sample(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (S, n, 3) at phase times `tau` (S,), clamped to [0, duration]."""
        tau = np.clip(np.asarray(tau, float), 0.0, self.duration)
        pos = np.broadcast_to(self.base, (len(tau), *self.base.shape)).copy()
        vel = np.zeros_like(pos)
        for prof, axis in self.terms:
            s, ds = prof.evaluate(tau)
            pos += s[:, :, None] * axis[None]
            vel += ds[:, :, None] * axis[None]
        return pos, vel

    @property
    def end(self) -> np.ndarray:
        return self.sample(np.array([self.duration]))[0][0]


def _pieces(traj: Trajectory, dof: int = 0) -> list[tuple[float, float, float, float, float]]:
    prof = traj.profiles[0][dof]
    if prof.accel.duration > 0:  # only for targets that are not at rest, which we never ask for
        raise RuntimeError("ruckig returned a final acceleration phase for a rest-to-rest move")
    out, t = [], 0.0
    brake = prof.brake
    if brake.duration > 0:
        for k in range(2):
            if brake.t[k] > 0:
                out.append((t, brake.p[k], brake.v[k], brake.a[k], brake.j[k]))
                t += brake.t[k]
    for k in range(7):
        if prof.t[k] > 0:
            out.append((t, prof.p[k], prof.v[k], prof.a[k], prof.j[k]))
            t += prof.t[k]
    out.append((max(t, traj.duration), prof.pf, prof.vf, prof.af, 0.0))
    return out


def _on_grid(duration: float, dt: float) -> float:
    return math.ceil(duration / dt - 1e-6) * dt


class _Solver:
    """One reused ruckig instance per degree-of-freedom count (allocation is most of the cost)."""

    def __init__(self, dofs: int):
        self.otg, self.inp, self.traj = Ruckig(dofs), InputParameter(dofs), Trajectory(dofs)

    def solve(self, p0, v0, p1, v_max, v_min, a_max, j_max, duration: float | None = None) -> Trajectory:
        inp = self.inp
        inp.current_position, inp.current_velocity, inp.current_acceleration = p0, v0, [0.0] * len(p0)
        inp.target_position, inp.target_velocity, inp.target_acceleration = p1, [0.0] * len(p0), [0.0] * len(p0)
        inp.max_velocity, inp.min_velocity = v_max, v_min
        inp.max_acceleration, inp.max_jerk = a_max, j_max
        inp.minimum_duration = duration
        result = self.otg.calculate(inp, self.traj)
        if result != Result.Working:
            raise RuntimeError(f"ruckig could not time a move from {p0} to {p1}: {result}")
        return self.traj


def speed_limit(horiz: float, up: float, down: float, limits: Limits) -> float:
    """Largest rate along a move that covers `horiz` horizontally, `up` climbing and `down`
    descending per unit, keeping horizontal, climb and descent speeds in limits."""
    return min(limits.max_speed_xy / horiz if horiz > _EPS else math.inf,
               limits.max_speed_up / up if up > _EPS else math.inf,
               limits.max_speed_down / down if down > _EPS else math.inf)


def capt_move(starts: np.ndarray, goals: np.ndarray, limits: Limits, dt: float) -> Motion:
    """All vehicles on straight lines, one common jerk-limited profile, arriving together."""
    delta = goals - starts
    lengths = np.linalg.norm(delta, axis=1)
    if lengths.max(initial=0.0) < _EPS:
        return Motion(0.0, goals.copy())
    horiz = np.linalg.norm(delta[:, :2], axis=1).max()
    v = speed_limit(horiz, delta[:, 2].max(), -delta[:, 2].min(), limits)
    a, j = limits.max_acceleration / lengths.max(), limits.max_jerk / lengths.max()
    solver = _Solver(1)
    fastest = solver.solve([0.0], [0.0], [1.0], [v], [-v], [a], [j]).duration
    duration = _on_grid(fastest, dt)
    beta = _pieces(solver.solve([0.0], [0.0], [1.0], [v], [-v], [a], [j], duration))
    return Motion(duration, starts.copy(), ((Profiles.from_pieces([beta]), delta),))


def line_moves(starts: np.ndarray, goals: np.ndarray, limits: Limits, dt: float,
               velocities: np.ndarray | None = None) -> Motion:
    """Each vehicle its own ruckig profile to its goal, all stretched to the slowest one's duration."""
    n = len(starts)
    delta = goals - starts
    dist = np.linalg.norm(delta, axis=1)
    moving_fast = np.zeros(n, bool) if velocities is None else np.linalg.norm(velocities, axis=1) > 1e-3
    solver1, solver3 = _Solver(1), _Solver(3)
    xy, sq3 = limits.max_speed_xy / math.sqrt(2), math.sqrt(3)
    axis_limits = ([xy, xy, limits.max_speed_up], [-xy, -xy, -limits.max_speed_down],
                   [limits.max_acceleration / sq3] * 3, [limits.max_jerk / sq3] * 3)

    def solve(i: int, duration: float | None) -> Trajectory:
        if moving_fast[i]:
            return solver3.solve(list(starts[i]), list(velocities[i]), list(goals[i]), *axis_limits, duration)
        d = delta[i] / dist[i]
        v = speed_limit(math.hypot(d[0], d[1]), d[2], -d[2], limits)
        return solver1.solve([0.0], [0.0], [float(dist[i])], [v], [-v], [limits.max_acceleration],
                             [limits.max_jerk], duration)

    active = np.flatnonzero((dist > _EPS) | moving_fast)
    if len(active) == 0:
        return Motion(0.0, goals.copy())
    duration = _on_grid(max(solve(i, None).duration for i in active), dt)
    rest = [[(0.0, 0.0, 0.0, 0.0, 0.0)]]
    along: list = rest * n
    axes: list[list] = [rest * n for _ in range(3)]
    for i in active:
        traj = solve(i, duration)
        if moving_fast[i]:
            for k in range(3):
                axes[k][i] = _pieces(traj, k)
        else:
            along[i] = _pieces(traj)
    line_rows = ~moving_fast & (dist > _EPS)
    base = np.where(moving_fast[:, None], 0.0, starts)
    unit = np.zeros_like(delta)
    unit[line_rows] = delta[line_rows] / dist[line_rows, None]
    terms: list[tuple[Profiles, np.ndarray]] = [(Profiles.from_pieces(along), unit)]
    if moving_fast.any():
        for k in range(3):
            axis = np.zeros((n, 3))
            axis[moving_fast, k] = 1.0
            terms.append((Profiles.from_pieces(axes[k]), axis))
    return Motion(duration, base, tuple(terms))


def brake(positions: np.ndarray, velocities: np.ndarray, limits: Limits, dt: float) -> Motion:
    """Everyone brakes to a stop along its velocity with one common profile: position p + sigma(t) * v,
    sigma' going from 1 to 0 (jerk-limited, as hard as the fastest vehicle may). Every pair's relative
    motion is then a straight line, as in a CAPT cruise; braking a CAPT cruise keeps its lines."""
    fastest = float(np.linalg.norm(velocities, axis=1).max(initial=0.0))
    if fastest < 1e-3:
        return Motion(0.0, positions.copy())
    a, j = limits.max_acceleration / fastest, limits.max_jerk / fastest  # on sigma, whose speed starts at 1
    t_j = min(a / j, math.sqrt(1.0 / j))  # jerk phases; a plateau of the peak deceleration if it is reached
    peak = j * t_j
    t_a = 1.0 / peak - t_j
    v1 = 1.0 - peak * t_j / 2
    p1 = t_j - j * t_j**3 / 6
    v2, p2 = v1 - peak * t_a, p1 + v1 * t_a - peak * t_a**2 / 2
    end = t_a + 2 * t_j
    pieces = [(0.0, 0.0, 1.0, 0.0, -j), (t_j, p1, v1, -peak, 0.0), (t_j + t_a, p2, v2, -peak, j),
              (end, (end) / 2, 0.0, 0.0, 0.0)]  # symmetric speed profile: the distance is half the time
    return Motion(_on_grid(end, dt), positions.copy(), ((Profiles.from_pieces([pieces]), velocities.copy()),))


def hold(positions: np.ndarray, duration: float, dt: float) -> Motion:
    """Everyone stays put for `duration` (rounded up to the sample grid)."""
    return Motion(_on_grid(duration, dt), positions.copy())
