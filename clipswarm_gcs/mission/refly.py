"""Flying a mission record again: its setpoints as a plan, moved to where the vehicles stand and re-checked.

`recorded_plan` reads what a completed mission streamed; `rehomed` is that plan for a fleet whose
vehicles booted at `origins`, checked again, as a new plan (the recorded one is left as it was).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet_file import Limits
from clipswarm_gcs.frames import enu_to_ned_vector, ned_to_enu
from clipswarm_gcs.mission.analysis import following, lead_s, require_plan
from clipswarm_gcs.mission.record import MissionRecord
from clipswarm_gcs.planning.safety import check
from clipswarm_gcs.planning.types import Phase, Plan

RESAMPLING_SLACK = 1.05
"""Speeds and accelerations of resampled 20 Hz setpoints may exceed the limits by 5 %; distances get no slack."""


def recorded_plan(rec: MissionRecord) -> Plan:
    """The plan-following setpoints of a completed mission as a `Plan` (show frame, uniform samples).

    The plan covers what the ground station streamed in offboard: from the first hover after
    take-off to the last hover before landing; PX4 flies the take-off and landing again. Setpoints
    sent ahead of the reference (`airframe.lead_s`) are read as the reference they were sent for.
    """
    if not rec.complete or rec.end.get("outcome") != "completed":
        outcome = rec.end.get("outcome") if rec.end else "cut off"
        raise UserError(f"mission record {rec.path} did not complete (outcome: {outcome}); only a completed "
                        "mission can be flown again")
    plan = require_plan(rec)
    rows = {sid: following(sp) for sid, sp in rec.setpoints.items() if sid in plan.sysids}
    rows = {sid: sp[np.argsort(sp[:, 1], kind="stable")] for sid, sp in rows.items() if len(sp) >= 2}
    if not rows:
        raise UserError(f"mission record {rec.path} has no plan-following setpoints to fly again")
    start = max(sp[0, 1] for sp in rows.values())
    end = min(sp[-1, 1] for sp in rows.values())
    hz = plan.sample_hz
    times = start + np.arange(int(math.floor((end - start) * hz + 1e-9)) + 1) / hz
    idx = [plan.sysids.index(sid) for sid in sorted(rows)]
    if lead_s(rec) > 0:  # sent ahead of the reference: the plan at those times is what was meant
        pos, vel = (x[:, idx] for x in plan.sample(times))
    else:
        pos, vel = _resampled(rows, [plan.homes[i] for i in idx], times)
    phases = [Phase(p.name, max(p.t_start, start) - start, min(p.t_end, end) - start, p.formation, p.layers)
              for p in plan.phases if p.t_end > start and p.t_start < end]
    vehicles = [dict(plan.vehicles[i], index=j, active=True) for j, i in enumerate(idx)]
    return Plan(vehicles=vehicles, formations=plan.formations, assignment=[], phases=phases, sample_hz=hz,
                positions=pos, velocities=vel, limits=plan.limits, show=plan.show,
                options={**plan.options, "replay_of": str(rec.path)}, fleet=plan.fleet, safety=None)


def _resampled(rows: dict[int, np.ndarray], homes: list[np.ndarray], times: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Show-frame positions and velocities (S, n, 3) of the vehicles' setpoint rows (by sysid) at plan times."""
    pos = np.zeros((len(times), len(rows), 3))
    vel = np.zeros_like(pos)
    for j, sid in enumerate(sorted(rows)):
        sp, home = rows[sid], homes[j]
        for k in range(3):
            pos[:, j, k] = np.interp(times, sp[:, 1], ned_to_enu(sp[:, 2:5], home)[:, k])
            # the NED <-> ENU swap is its own inverse
            vel[:, j, k] = np.interp(times, sp[:, 1], enu_to_ned_vector(sp[:, 5:8])[:, k])
    return pos, vel


def rehomed(recorded: Plan, origins: dict[int, np.ndarray], tolerance_m: float) -> Plan:
    """`recorded` flown from `origins` (sysid -> where each vehicle booted, its NED origin in the show
    frame), with its safety checked again; refused where a vehicle stands over `tolerance_m` from the
    home it flew from in the record, since the setpoints would then be off by as much."""
    vehicles = []
    for v in recorded.vehicles:
        origin = np.asarray(origins[v["sysid"]], float)
        offset = float(np.linalg.norm(origin[:2] - np.asarray(v["home"])[:2]))
        if offset > tolerance_m:
            raise UserError(f"{v['name']} stands {offset:.1f} m from where it flew from in the record; "
                            f"re-flying needs it within {tolerance_m:g} m, nothing was armed")
        vehicles.append({**v, "home": [float(x) for x in origin]})
    slack = {k: v * RESAMPLING_SLACK for k, v in recorded.limits.items()
             if k.startswith("max_speed") or k == "max_acceleration"}
    safety = check(recorded.positions, recorded.velocities, recorded.sample_hz,
                   Limits.model_validate({**recorded.limits, **slack}))
    return replace(recorded, vehicles=vehicles, safety=safety)
