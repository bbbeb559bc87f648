"""What the view page draws, as JSON-ready data: the scene that stays, and frames that move.

A frame is the fleet at one moment, in the show frame (east, north, up, metres): per vehicle
its position, its last setpoint (the page's ghost), mode, armed, battery, link age, tracking
error, status and faults; and the flight's phase, progress, light colour (the plan's, at the
plan time the setpoints follow: `Plan.light_at`) and latest messages. Live frames
come from the vehicles' latest state (what the terminal table shows); a record's frames are
resampled from its telemetry and setpoints on a `VIEW_HZ` grid and sent to the page in columns,
so that the page can play, pause and scrub them by itself.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from clipswarm_gcs.colour import SHOW_WHITE, Colour
from clipswarm_gcs.fleet.stream import PlanPath
from clipswarm_gcs.fleet.vehicle import VehicleState
from clipswarm_gcs.fleet_file import FleetConfig
from clipswarm_gcs.frames import ned_to_enu
from clipswarm_gcs.mission.analysis import TRACK_GAP_S, flown_positions, lights_flown, plan_times
from clipswarm_gcs.mission.record import TOLD_EVENTS, MissionRecord
from clipswarm_gcs.planning.types import Plan

VIEW_HZ = 10.0
"""Frames a second, live and in a replay: the page needs no more to look smooth at show speeds."""
MESSAGES_KEPT = 12
"""Latest messages a frame carries (decisions, faults, warnings)."""


def point(p: Iterable[float] | None) -> list[float] | None:
    if p is None:
        return None
    values = [round(float(v), 2) for v in p]
    return None if any(math.isnan(v) for v in values) else values


def scene(title: str, vehicles: Sequence[tuple[int, str, Sequence[float]]], *, formations: Sequence[dict[str, Any]] = (),
          geofence: Sequence[Sequence[float]] | None = None, max_altitude: float | None = None) -> dict[str, Any]:
    """The static scene: vehicles (sysid, name, home = NED origin in the show frame), formation
    targets (show frame), the geofence polygon (east, north) and the ceiling."""
    return {"title": title,
            "vehicles": [{"sysid": int(s), "name": n, "home": point(h)} for s, n, h in vehicles],
            "formations": [{"prompt": f.get("prompt", ""),
                            "colour": Colour.from_dict(f["colour"]).hex if f.get("colour") else SHOW_WHITE.hex,
                            "normal": [float(x) for x in f.get("normal", (0.0, 0.0, 1.0))],
                            "targets": [point(p) for p in f["targets"]]} for f in formations],
            "geofence": [[float(e), float(n)] for e, n in geofence] if geofence else None,
            "max_altitude": max_altitude}


def fleet_scene(config: FleetConfig, title: str) -> dict[str, Any]:
    """The scene before there is a plan: the fleet file's homes and limits."""
    return scene(title, list(zip(config.sysids, config.names, config.homes())),
                 geofence=config.limits.geofence, max_altitude=config.limits.max_altitude)


def plan_scene(plan: Plan, title: str) -> dict[str, Any]:
    """The scene of a plan: its homes (the vehicles' real NED origins) and its formations."""
    return scene(title, list(zip(plan.sysids, plan.names, plan.homes)), formations=plan.formations,
                 geofence=plan.limits.get("geofence"), max_altitude=plan.limits.get("max_altitude"))


def vehicle_frame(s: VehicleState, origin: Sequence[float], now: float) -> dict[str, Any]:
    """One vehicle's part of a live frame; positions in the show frame (origin: its NED origin there)."""
    age = s.link_age(now)
    return {"sysid": s.sysid, "p": point(None if s.ned is None else ned_to_enu(np.asarray(s.ned), origin)),
            "sp": point(None if s.setpoint is None else ned_to_enu(np.asarray(s.setpoint[:3]), origin)),
            "mode": s.mode, "armed": s.armed, "status": s.status.value, "light": None if s.light is None else s.light.hex,
            "battery": None if s.battery_pct is None else round(s.battery_pct),
            "link_s": None if math.isinf(age) else round(age, 2),
            "err": None if s.error_m is None else round(s.error_m, 2), "faults": list(s.faults)}


def event_text(e: dict[str, Any]) -> tuple[str, str]:
    """A record event as the line (and rich style) the live run printed for it, near enough."""
    d = e.get("detail", {})
    who = f"vehicle {e['sysid']}" if e.get("sysid") is not None else "fleet"
    what = e["what"]
    if what == "fault":
        peer = f" and {d['peer']}" if d.get("peer") is not None else ""
        return f"fault: {d.get('fault')} ({who}{peer})" + (f": {d['detail']}" if d.get("detail") else ""), "bold red"
    if what == "policy":
        return f"{d.get('policy')}: {d.get('reason', '')}", "bold yellow"
    if what == "touchdown":
        return f"{who} touched down {d.get('distance_m', 0):.2f} m from home", ""
    text = ", ".join(f"{k} {v}" for k, v in d.items() if not isinstance(v, (list, dict)))
    return f"{what.replace('_', ' ')} ({who})" + (f": {text}" if text else ""), "yellow"


def _step_values(rows: list[list[Any]], times: np.ndarray, default: Any) -> list[Any]:
    """The latest value of a telemetry field (rows [t, value, ...]) at each time."""
    if not rows:
        return [default] * len(times)
    ts = np.asarray([r[0] for r in rows], float)
    k = np.searchsorted(ts, times, side="right") - 1
    return [rows[i][1] if i >= 0 else default for i in k]


def _setpoints_enu(sp: np.ndarray, origin: np.ndarray, times: np.ndarray) -> np.ndarray:
    """The setpoint in force at each time (the last one sent, within TRACK_GAP_S), show frame; NaN: none."""
    out = np.full((len(times), 3), np.nan)
    if len(sp) == 0:
        return out
    k = np.searchsorted(sp[:, 0], times, side="right") - 1
    fresh = (k >= 0) & (times - sp[np.maximum(k, 0), 0] <= TRACK_GAP_S)
    out[fresh] = ned_to_enu(sp[k[fresh], 2:5], origin)
    return out


def record_frames(rec: MissionRecord, hz: float = VIEW_HZ) -> dict[str, Any]:
    """A record's frames in columns (frame i, vehicle j): times, positions, setpoints, errors, modes,
    armed, battery, link age, phase, progress and the fleet's light, and the messages with their times."""
    plan = Plan.from_dict(rec.plan)
    times, pos = flown_positions(rec, plan, hz)
    sp = np.stack([_setpoints_enu(rec.setpoints.get(s, np.zeros((0, 11))), plan.homes[j], times)
                   for j, s in enumerate(plan.sysids)], axis=1) if len(times) else np.zeros((0, len(plan.sysids), 3))
    err = np.linalg.norm(pos - sp, axis=-1)
    tm = rec.telemetry
    modes = [_step_values(tm.get("mode", {}).get(s, []), times, "UNKNOWN") for s in plan.sysids]
    armed = [_step_values(tm.get("armed", {}).get(s, []), times, False) for s in plan.sysids]
    battery = [_step_values(tm.get("battery", {}).get(s, []), times, None) for s in plan.sysids]
    heard = [np.asarray([r[0] for r in tm.get("ned", {}).get(s, [])], float) for s in plan.sysids]
    phases = [(e["t"], e["detail"]["phase"]) for e in rec.events_of("phase")]
    phase_names = sorted({p for _, p in phases} | {"connecting"})
    phase_at = _step_values([[t, p] for t, p in phases], times, "connecting")
    followed = plan_times(rec, times)  # NaN where no setpoint followed the plan
    path = PlanPath(plan)  # progress as the live run counts it: through the offboard part of the plan
    span = max(path.end - path.start, 1e-9)
    reached = np.maximum.accumulate(np.nan_to_num(followed, nan=path.start)) if len(times) else followed

    def link_age(h: np.ndarray) -> list[float | None]:
        k = np.searchsorted(h, times, side="right") - 1
        return [None if i < 0 else round(float(t - h[i]), 2) for i, t in zip(k, times)]

    def cells(a: np.ndarray) -> list[list[Any]]:
        return [[point(p) for p in row] for row in a]

    return {"t": [round(float(t), 2) for t in times], "sysids": plan.sysids,
            "p": cells(pos), "sp": cells(sp),
            "err": [[None if math.isnan(e) else round(float(e), 2) for e in row] for row in err],
            "mode": [list(col) for col in zip(*modes)] if modes else [],
            "armed": [[bool(a) for a in col] for col in zip(*armed)] if armed else [],
            "battery": [[None if b is None else round(b) for b in col] for col in zip(*battery)] if battery else [],
            "link_s": [list(col) for col in zip(*(link_age(h) for h in heard))] if heard else [],
            "phase": [phase_names.index(p) for p in phase_at], "phases": phase_names,
            "light": [c.hex for c in lights_flown(plan, followed)],
            "progress": [round(float(np.clip((t - path.start) / span, 0.0, 1.0)), 4) for t in reached],
            "messages": [[round(e["t"], 2), *event_text(e)] for e in rec.events if e["what"] in TOLD_EVENTS]}
