"""A simulator's ground truth beside a mission record: where the vehicles really were.

The ground station flies by PX4's estimate and records it; on PX4 SITL SIH the estimate was
0.4-0.9 m off the truth in flight, so a record alone says less than how close the vehicles came.
SIH's truth is read per instance with `px4-listener --instance N vehicle_local_position_groundtruth`;
saved as `truth.txt.gz` beside the record (one line a sample, `unix_time instance n e d`, NED metres
from the home the instance was started at), `replay` reads it.

- `load_truth`: the file as tracks per sysid (instance i is sysid i + 1, `px4.sitl_system_id`), on
  the record's clock (its header's `t0_unix`) and in the frame the record flew each vehicle in.
  That frame's origin is the home the vehicle reported (GPS: in SIH up to 0.4 m and 1.3 m off), the
  truth's is the fleet file's home, where the instance really started; so the truth is moved by
  their difference, and a position in the show frame is where the vehicle really was.
- `with_truth`: the record with the truth for its positions, so every analysis of
  `mission.analysis` (tracking against the plan, the closest pair) reads the truth unchanged.
- `true_touchdowns` and `estimate_errors`: where each vehicle really came to rest, and how far the
  estimate was from the truth.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from clipswarm_gcs import px4
from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet_file import FleetConfig
from clipswarm_gcs.mission.analysis import require_plan, track_at
from clipswarm_gcs.mission.record import MissionRecord, read_maybe_gzipped

TRUTH_NAME = "truth.txt.gz"


def truth_beside(rec: MissionRecord) -> Path | None:
    """The truth file in the record's mission folder, if there is one."""
    path = rec.path.parent / TRUTH_NAME
    return path if path.is_file() else None


def load_truth(path: Path, rec: MissionRecord) -> dict[int, np.ndarray]:
    """sysid -> (k, 4) t, n, e, d of the simulator's truth in the record's frame of that vehicle (see above),
    t on the record's clock, in time order; vehicles the record's plan does not fly are left out."""
    t0 = rec.header.get("t0_unix")
    if t0 is None or rec.fleet is None:
        raise UserError(f"{rec.path} has no t0_unix or no fleet file in it, so {path} cannot be put on its "
                        "clock and homes")
    plan = require_plan(rec)
    config = FleetConfig.from_dict(rec.fleet["config"])
    started_at = dict(zip(config.sysids, config.homes()))
    try:
        rows = np.loadtxt(read_maybe_gzipped(path).decode().splitlines(), ndmin=2)
    except (ValueError, UnicodeDecodeError) as err:
        raise UserError(f"{path} is not ground truth of 'unix_time instance n e d' lines ({err}); "
                        "write one px4-listener sample a line") from None
    if rows.shape[1] != 5:
        raise UserError(f"{path} has {rows.shape[1]} columns a line, not 5 (unix_time instance n e d)")
    rows = rows[np.argsort(rows[:, 0], kind="stable")]
    tracks = {}
    for instance in np.unique(rows[:, 1]).astype(int).tolist():
        sid = px4.sitl_system_id(instance)
        if sid not in plan.sysids or sid not in started_at:
            continue
        east, north, up = started_at[sid] - plan.homes[plan.sysids.index(sid)]
        mine = rows[rows[:, 1] == instance]
        tracks[sid] = np.column_stack([mine[:, 0] - t0, mine[:, 2:5] + (north, east, -up)])
    return tracks


def with_truth(rec: MissionRecord, truth: dict[int, np.ndarray]) -> MissionRecord:
    """The record with the truth for its positions (velocities unknown: NaN); vehicles the truth lacks keep none."""
    ned = {sid: np.column_stack([track, np.full((len(track), 3), np.nan)]).tolist() for sid, track in truth.items()}
    return dataclasses.replace(rec, telemetry={**rec.telemetry, "ned": ned})


def true_touchdowns(rec: MissionRecord, truth: dict[int, np.ndarray]) -> dict[int, float]:
    """sysid -> horizontal distance (m) from where it took off at which each vehicle the record saw touch down
    came to rest: the truth's last sample against its first."""
    return {e["sysid"]: float(math.dist(truth[e["sysid"]][-1, 1:3], truth[e["sysid"]][0, 1:3]))
            for e in rec.events_of("touchdown") if len(truth.get(e["sysid"], ())) > 1}


def estimate_errors(rec: MissionRecord, truth: dict[int, np.ndarray], airborne_m: float = 0.5
                    ) -> dict[int, tuple[float, float]]:
    """sysid -> (mean, max) distance (m) of PX4's estimate from the truth while the vehicle was more than
    `airborne_m` up: the part of the true tracking error no ground station sees."""
    out = {}
    for sid, true in truth.items():
        at = track_at(rec.track(sid), true[:, 0])
        seen = np.isfinite(at[:, 0]) & (-true[:, 3] > airborne_m)
        if not seen.any():
            continue
        d = np.linalg.norm(at[seen] - true[seen, 1:4], axis=1)
        out[sid] = (float(d.mean()), float(d.max()))
    return out
