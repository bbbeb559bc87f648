"""What a mission record says about its flight: the app's analysis of planned against flown.

- `tracking_errors`: per vehicle, the distance between each telemetry position and the
  setpoint in force at that moment, while the vehicle followed the plan (mean, 99th
  percentile, max), and the same over the last second of each formation hold (how well the
  shape was held); `tracking_allowance` is what the plan kept room for.
- `touchdowns`: how far from home each vehicle touched down (the manager's events).
- `closest_flown`: the closest two vehicles came in the air, from telemetry, beside the
  closest pair of the plan (`closest_planned`).
- `flown_positions`: every vehicle's telemetry in the show frame on one time grid.
- `plan_times` / `lights_flown`: the plan time the setpoints followed at each mission time,
  and the light the plan gave then.
- `lights_shown` / `light_then`: the lights each vehicle acknowledged (the record's `light`
  events), and which one it showed at a mission time.

Numbers only: the pictures and tables made of them are `mission.report`'s, so that the
pipeline, the live view and the fidelity check read a record without drawing anything.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from clipswarm_gcs.colour import NEUTRAL, Colour
from clipswarm_gcs.errors import UserError
from clipswarm_gcs.frames import enu_to_ned, ned_to_enu
from clipswarm_gcs.mission.record import MissionRecord
from clipswarm_gcs.planning.types import Plan

FOLLOW_GAP_S = 0.25  # setpoints further apart than this end a stretch of plan-following
HOLD_END_S = 1.0
TRACK_GAP_S = 0.5  # no position is made up across a telemetry gap longer than this (a lost link)
AIRBORNE_M = 0.5  # height over its home above which a vehicle counts as in the air


@dataclass
class TrackingError:
    sysid: int
    samples: int
    mean_m: float
    p99_m: float
    max_m: float
    hold_end_m: float  # mean error over the last second of the formation hold(s); nan if never held


def _plan_of(rec: MissionRecord) -> Plan | None:
    return Plan.from_dict(rec.plan) if rec.plan else None


def following(sp: np.ndarray) -> np.ndarray:
    """Rows of a vehicle's setpoints (t, plan_t, ...) sent while it followed the plan."""
    return sp[np.isfinite(sp[:, 1])] if len(sp) else sp


def _interpolate(ts: np.ndarray, values: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`values` (rows at times `ts`) linear at times `t`; mask of the times inside a stretch."""
    k = np.clip(np.searchsorted(ts, t) - 1, 0, len(ts) - 2)
    inside = (t >= ts[0]) & (t <= ts[-1]) & (ts[k + 1] - ts[k] <= FOLLOW_GAP_S)
    u = np.clip((t - ts[k]) / np.maximum(ts[k + 1] - ts[k], 1e-9), 0.0, 1.0)
    u = u.reshape(-1, *([1] * (values.ndim - 1)))
    return values[k] * (1 - u) + values[k + 1] * u, inside


def errors_along(setpoints: np.ndarray, track: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance from each track sample (t, n, e, d) to the setpoint (t, n, e, d rows) in force then.

    Setpoints are linear between sends; the mask says which samples fall inside a stretch of them."""
    ned, inside = _interpolate(setpoints[:, 0], setpoints[:, 1:4], track[:, 0])
    return np.linalg.norm(track[:, 1:4] - ned, axis=1), inside


def lead_s(rec: MissionRecord) -> float:
    """How far (s) the record's setpoints were sent ahead of the reference (`airframe.lead_s`; 0 before it existed)."""
    return float((rec.fleet or {}).get("config", {}).get("airframe", {}).get("lead_s", 0.0))


def references(rec: MissionRecord, sysid: int, sp: np.ndarray) -> np.ndarray:
    """(k, 4) t, n, e, d: where the vehicle was meant to be at each of its setpoint rows.

    The record's rows are what was sent; sent ahead of the reference (`lead_s`), those that followed
    the plan are not where the vehicle should have been: that is the plan at the row's plan time."""
    out = sp[:, [0, 2, 3, 4]]
    plan = _plan_of(rec) if lead_s(rec) > 0 else None
    followed = np.isfinite(sp[:, 1])
    if plan is None or sysid not in plan.sysids or not followed.any():
        return out
    i = plan.sysids.index(sysid)
    pos, _ = plan.sample(sp[followed, 1])
    out = out.copy()
    out[followed, 1:] = enu_to_ned(pos[:, i], plan.homes[i])
    return out


def vehicle_errors(rec: MissionRecord, sysid: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(times, errors, plan times) of one vehicle while it followed the plan, from where it was meant to be."""
    sp = following(rec.setpoints.get(sysid, np.zeros((0, 11))))
    track = rec.track(sysid)
    if len(sp) < 2 or len(track) == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    err, inside = errors_along(references(rec, sysid, sp), track)
    plan_t, _ = _interpolate(sp[:, 0], sp[:, 1], track[:, 0])
    return track[inside, 0], err[inside], plan_t[inside]


def tracking_errors(rec: MissionRecord) -> list[TrackingError]:
    """Per-vehicle tracking error of a record (vehicles that never followed the plan are left out)."""
    plan = _plan_of(rec)
    holds = [p for p in plan.phases if p.name == "hold"] if plan else []
    out = []
    for sid in sorted(rec.setpoints):
        t, err, plan_t = vehicle_errors(rec, sid)
        if len(err) == 0:
            continue
        ends = [err[(plan_t >= h.t_end - HOLD_END_S) & (plan_t <= h.t_end)] for h in holds]
        ends = [e for e in ends if len(e)]
        hold_end = float(np.mean(np.concatenate(ends))) if ends else math.nan
        out.append(TrackingError(sid, len(err), float(err.mean()), float(np.percentile(err, 99)), float(err.max()),
                                 hold_end))
    return out


def tracking_allowance(rec: MissionRecord) -> float | None:
    """The tracking allowance (m) the record's plan kept its setpoints apart for, or None without a plan:
    a vehicle further off its setpoint than this flew closer to the others than the plan allowed for."""
    return None if rec.plan is None else rec.plan["limits"].get("tracking_allowance")


def plan_times(rec: MissionRecord, times: np.ndarray) -> np.ndarray:
    """The plan time the setpoints followed at each mission time (NaN where none followed the plan)."""
    rows = np.concatenate([following(sp)[:, :2] for sp in rec.setpoints.values() if len(sp)] or [np.zeros((0, 2))])
    ts, first = np.unique(rows[:, 0], return_index=True)
    if len(ts) < 2:
        return np.full(len(times), np.nan)
    plan_t, inside = _interpolate(ts, rows[first, 1], np.asarray(times, float))
    return np.where(inside, plan_t, np.nan)


def lights_flown(plan: Plan, plan_t: np.ndarray) -> list[Colour]:
    """The light the plan gives at each followed plan time (`Plan.light_at`; NaN, off the plan: NEUTRAL)."""
    return [plan.light_at(pt) if math.isfinite(pt) else NEUTRAL for pt in np.asarray(plan_t, float).tolist()]


def lights_shown(rec: MissionRecord) -> dict[int, list[tuple[float, Colour]]]:
    """sysid -> [(mission time, colour)] of every light the vehicle acknowledged, in order."""
    shown: dict[int, list[tuple[float, Colour]]] = {}
    for e in rec.events_of("light"):
        shown.setdefault(e["sysid"], []).append((e["t"], Colour(e["detail"]["name"], tuple(e["detail"]["rgb"]))))
    return shown


def light_then(shown: list[tuple[float, Colour]], t: float) -> Colour | None:
    """The light a vehicle showed at mission time `t`, from its `lights_shown` (None: none set yet)."""
    before = [colour for at, colour in shown if at <= t]
    return before[-1] if before else None


def touchdowns(rec: MissionRecord) -> dict[int, float]:
    """sysid -> horizontal distance (m) from its home at which each vehicle touched down."""
    return {e["sysid"]: e["detail"]["distance_m"] for e in rec.events_of("touchdown")}


@dataclass
class ClosestPair:
    distance_m: float
    t: float  # mission time (flown) or plan time (planned), s
    sysids: tuple[int, int]


def flown_positions(rec: MissionRecord, plan: Plan, hz: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """Every plan vehicle's telemetry in the show frame on one time grid: times (S,), positions (S, N, 3).

    Linear between samples; NaN outside a vehicle's telemetry and across gaps over TRACK_GAP_S."""
    tracks = [flown_enu(rec, plan, sid) for sid in plan.sysids]
    spans = [(t[0, 0], t[-1, 0]) for t in tracks if len(t) > 1]
    if not spans:
        return np.zeros(0), np.zeros((0, len(tracks), 3))
    times = np.arange(min(a for a, _ in spans), max(b for _, b in spans), 1.0 / hz)
    return times, np.stack([track_at(track, times) for track in tracks], axis=1)


def track_at(track: np.ndarray, times: np.ndarray) -> np.ndarray:
    """A track's (t, x, y, z rows) positions at `times`, (len(times), 3): linear between samples, NaN outside
    the track and across its gaps over TRACK_GAP_S (no position is made up across a lost link)."""
    pos = np.full((len(times), 3), np.nan)
    if len(track) < 2:
        return pos
    k = np.clip(np.searchsorted(track[:, 0], times), 1, len(track) - 1)
    known = (times >= track[0, 0]) & (times <= track[-1, 0]) & (track[k, 0] - track[k - 1, 0] <= TRACK_GAP_S)
    for axis in range(3):
        pos[known, axis] = np.interp(times[known], track[:, 0], track[:, 1 + axis])
    return pos


def closest_flown(rec: MissionRecord, plan: Plan | None = None, hz: float = 10.0, chunk: int = 4_000_000
                  ) -> ClosestPair | None:
    """The closest two vehicles came while at least one of them was in the air (None: never two flew).

    Every pair at every grid sample, in blocks of about `chunk` distances; `plan`: the record's."""
    plan = plan or require_plan(rec)
    times, pos = flown_positions(rec, plan, hz)
    n = pos.shape[1]
    if n < 2 or len(times) == 0:
        return None
    air = pos[..., 2] - plan.homes[None, :, 2] > AIRBORNE_M  # NaN compares False
    upper = np.triu(np.ones((n, n), bool), 1)
    best = (np.inf, 0, 0, 0)
    step = max(1, chunk // (n * n))
    for lo in range(0, len(times), step):
        p, a = pos[lo:lo + step], air[lo:lo + step]
        d = np.linalg.norm(p[:, :, None] - p[:, None], axis=-1)
        d = np.where(upper & (a[:, :, None] | a[:, None]) & np.isfinite(d), d, np.inf)
        k, i, j = np.unravel_index(np.argmin(d), d.shape)
        if d[k, i, j] < best[0]:
            best = (float(d[k, i, j]), lo + k, i, j)
    if not np.isfinite(best[0]):
        return None
    d, k, i, j = best
    return ClosestPair(d, float(times[k]), (plan.sysids[i], plan.sysids[j]))


def closest_planned(plan: Plan) -> ClosestPair | None:
    """The plan's closest pair, as its safety check found it."""
    s = plan.safety
    if s is None or not np.isfinite(s.min_distance):
        return None
    return ClosestPair(s.min_distance, s.min_distance_t, tuple(plan.sysids[i] for i in s.min_distance_pair))


def flown_enu(rec: MissionRecord, plan: Plan, sysid: int) -> np.ndarray:
    """(k, 4) t, east, north, up of one vehicle's telemetry, in the show frame."""
    track = rec.track(sysid)
    i = plan.sysids.index(sysid)
    return np.column_stack([track[:, 0], ned_to_enu(track[:, 1:4], plan.homes[i])]) if len(track) else \
        np.zeros((0, 4))


def require_plan(rec: MissionRecord) -> Plan:
    plan = _plan_of(rec)
    if plan is None:
        raise UserError(f"mission record {rec.path} has no plan line (it was cut off before the plan); "
                        "nothing to compare the flight with")
    return plan
