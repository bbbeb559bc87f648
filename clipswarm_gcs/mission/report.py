"""A mission record shown: console tables, plots and the animation of planned against flown.

- `replay_report`: `clipswarm-gcs replay`, what the record holds, its tracking errors,
  closest pairs and lights, then plots and an animation.
- `errors_table`, `print_errors`: the per-vehicle tracking errors as a table, and the line naming
  the vehicles past the plan's tracking allowance (also after a flight).
- `print_truth`: the same from a simulator's ground truth beside the record (`mission.truth`), with
  how far PX4's estimate was off it.
- `plot_record`: planned vs flown tracks (in the show plane and seen from above) and the
  tracking error over time, as PNG files.
- `animate_record`: the formation over time (GIF with pillow, MP4 with ffmpeg), the vehicles
  in the light the plan gave them then (`analysis.lights_flown` at `analysis.plan_times`).

The numbers come from `mission.analysis`; this module only presents them.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from clipswarm_gcs.colour import NEUTRAL
from clipswarm_gcs.errors import UserError
from clipswarm_gcs.frames import heading_axes, ned_to_enu
from clipswarm_gcs.mission.analysis import (ClosestPair, TrackingError, closest_flown, closest_planned, flown_enu,
                                            lights_flown, lights_shown, plan_times, require_plan, touchdowns,
                                            tracking_allowance, tracking_errors, vehicle_errors)
from clipswarm_gcs.mission.record import TOLD_EVENTS, MissionRecord
from clipswarm_gcs.mission.truth import estimate_errors, load_truth, true_touchdowns, truth_beside, with_truth
from clipswarm_gcs.planning.types import Plan


def errors_table(errors: list[TrackingError], names: dict[int, str], landed_at: dict[int, float] | None = None,
                 allowance: float | None = None, source: str = "telemetry") -> Any:
    """A rich Table of per-vehicle tracking errors of positions from `source`, and the touchdown distances from
    home if given; with the plan's tracking `allowance`, the worst and 99th-percentile errors past it are marked."""
    from rich.table import Table

    landed_at = landed_at or {}
    title = f"tracking error ({source} vs setpoint while following the plan)"
    if allowance is not None:
        title += f", against the plan's tracking allowance {allowance:g} m"
    table = Table(title=title, header_style="bold")
    for col in ("id", "name", "samples", "mean m", "p99 m", "max m", "hold end m", "touchdown m"):
        table.add_column(col, justify="right")

    def metres(value: float) -> str:
        past = allowance is not None and value > allowance
        return f"[bold red]{value:.3f} past[/]" if past else f"{value:.3f}"

    for e in errors:
        table.add_row(str(e.sysid), names.get(e.sysid, ""), str(e.samples), f"{e.mean_m:.3f}", metres(e.p99_m),
                      metres(e.max_m), "-" if math.isnan(e.hold_end_m) else f"{e.hold_end_m:.3f}",
                      f"{landed_at[e.sysid]:.2f}" if e.sysid in landed_at else "-")
    return table


def allowance_line(errors: list[TrackingError], names: dict[int, str], allowance: float | None) -> str | None:
    """One line naming the vehicles whose worst tracking error passed the plan's allowance (None if none did, or
    the record has no plan): the separation the plan checked did not hold for them."""
    past = [e for e in errors if allowance is not None and e.max_m > allowance]
    if not past:
        return None
    who = ", ".join(f"{names.get(e.sysid, e.sysid)} {e.max_m:.2f} m (p99 {e.p99_m:.2f})" for e in past)
    return (f"past the tracking allowance of {allowance:g} m: {who}; the plan kept setpoints apart for "
            f"{allowance:g} m off track, so raise limits.tracking_allowance or fly slower")


def print_errors(console: Any, errors: list[TrackingError], names: dict[int, str],
                 landed_at: dict[int, float] | None, allowance: float | None, source: str = "telemetry") -> None:
    """The errors table, then the line naming the vehicles past the allowance if any did: after a flight and
    in a replay alike."""
    console.print(errors_table(errors, names, landed_at, allowance, source))
    past = allowance_line(errors, names, allowance)
    if past:
        console.print(past, style="yellow", highlight=False)


def _show_axes(plan: Plan) -> tuple[np.ndarray, np.ndarray, str, str]:
    """Two show-frame axes spanning the formation's plane, and their labels."""
    right, forward = heading_axes(float(plan.show.get("heading", 0.0)))
    if plan.show.get("plane", "vertical") == "vertical":
        return right, np.array([0.0, 0.0, 1.0]), "right of the heading (m)", "up (m)"
    return right, forward, "right of the heading (m)", "along the heading (m)"


def _save(fig: Any, path: Path) -> Path:
    """Lay out, write and free a figure."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_record(rec: MissionRecord, out_dir: Path) -> list[Path]:
    """tracks.png (planned vs flown, show plane and top view) and errors.png; returns the files."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plan = require_plan(rec)
    out_dir.mkdir(parents=True, exist_ok=True)
    a1, a2, l1, l2 = _show_axes(plan)
    fig, (ax_plane, ax_top) = plt.subplots(1, 2, figsize=(13, 6))
    colours = plt.get_cmap("tab20")
    for i, sid in enumerate(plan.sysids):
        c = colours(i % 20)
        planned = plan.positions[:, i]
        ax_plane.plot(planned @ a1, planned @ a2, "--", color=c, lw=0.8, alpha=0.7)
        ax_top.plot(planned[:, 0], planned[:, 1], "--", color=c, lw=0.8, alpha=0.7)
        flown = flown_enu(rec, plan, sid)
        if len(flown):
            ax_plane.plot(flown[:, 1:] @ a1, flown[:, 1:] @ a2, "-", color=c, lw=1.2, label=f"{sid}")
            ax_top.plot(flown[:, 1], flown[:, 2], "-", color=c, lw=1.2)
    for f in plan.formations:
        targets = np.asarray(f["targets"])
        ax_plane.scatter(targets @ a1, targets @ a2, marker="x", color="k", s=30, zorder=5)
    ax_plane.set(title="show plane: planned (dashed) vs flown", xlabel=l1, ylabel=l2, aspect="equal")
    ax_top.set(title="from above", xlabel="east (m)", ylabel="north (m)", aspect="equal")
    if len(plan.sysids) <= 20:
        ax_plane.legend(title="sysid", fontsize="small", ncols=2)
    tracks = _save(fig, out_dir / "tracks.png")

    fig, ax = plt.subplots(figsize=(11, 4.5))
    for i, sid in enumerate(sorted(rec.setpoints)):
        t, err, _ = vehicle_errors(rec, sid)
        if len(err):
            ax.plot(t, err, lw=0.9, color=colours(i % 20), label=str(sid))
    for e in rec.events:
        if e["what"] in ("fault", "policy"):
            ax.axvline(e["t"], color="red" if e["what"] == "fault" else "orange", lw=0.8, ls=":")
    ax.set(title="tracking error (telemetry vs setpoint)", xlabel="mission time (s)", ylabel="error (m)")
    if len(rec.setpoints) <= 20:
        ax.legend(title="sysid", fontsize="small", ncols=4)
    return [tracks, _save(fig, out_dir / "errors.png")]


def animate_record(rec: MissionRecord, out: Path, fps: float = 10.0, speed: float = 1.0) -> Path:
    """The formation as flown (dots, in the plan's light of the moment) and as commanded (rings) in the
    show plane, over the whole record, on a night-sky background."""
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise UserError(f"animation {out} must end in .gif or .mp4")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise UserError("an MP4 animation needs ffmpeg on PATH; install it, or ask for a .gif")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter

    plan = require_plan(rec)
    a1, a2, l1, l2 = _show_axes(plan)
    flown = {sid: flown_enu(rec, plan, sid) for sid in plan.sysids}
    flown = {sid: f for sid, f in flown.items() if len(f)}
    if not flown:
        raise UserError(f"mission record {rec.path} has no position telemetry to animate")
    commanded: dict[int, np.ndarray] = {}
    for sid, sp in rec.setpoints.items():
        if sid in plan.sysids and len(sp):
            i = plan.sysids.index(sid)
            commanded[sid] = np.column_stack([sp[:, 0], ned_to_enu(sp[:, 2:5], plan.homes[i])])
    t0 = min(f[0, 0] for f in flown.values())
    t1 = max(f[-1, 0] for f in flown.values())
    frames = np.arange(t0, t1, speed / fps)
    followed = plan_times(rec, frames)
    lights = lights_flown(plan, followed)
    allpts = np.concatenate([f[:, 1:] for f in flown.values()] + [plan.positions.reshape(-1, 3)])
    x, y = allpts @ a1, allpts @ a2
    pad = 2.0

    def at(track: np.ndarray, t: float) -> np.ndarray | None:
        if t < track[0, 0] or t > track[-1, 0]:
            return None
        return np.array([np.interp(t, track[:, 0], track[:, k]) for k in (1, 2, 3)])

    fig, ax = plt.subplots(figsize=(7, 6))
    ax.set(xlim=(x.min() - pad, x.max() + pad), ylim=(y.min() - pad, y.max() + pad), aspect="equal",
           xlabel=l1, ylabel=l2, facecolor="#0b0c1e")
    dots = ax.scatter([], [], s=40, color=NEUTRAL.hex, label="flown")
    rings = ax.scatter([], [], s=90, facecolors="none", edgecolors="0.6", label="setpoint")
    title = ax.set_title("")
    ax.legend(loc="upper right", fontsize="small")

    def draw(k: int) -> tuple[Any, ...]:
        t = frames[k]
        pts = [p for p in (at(f, t) for f in flown.values()) if p is not None]
        sps = [p for p in (at(c, t) for c in commanded.values()) if p is not None]
        dots.set_offsets(np.array([[p @ a1, p @ a2] for p in pts]) if pts else np.zeros((0, 2)))
        dots.set_color(lights[k].hex)
        rings.set_offsets(np.array([[p @ a1, p @ a2] for p in sps]) if sps else np.zeros((0, 2)))
        phase = plan.phase_at(followed[k]) if math.isfinite(followed[k]) else None
        shown = f"{plan.formations[phase.formation]['prompt']} ({phase.name})" \
            if phase is not None and phase.formation is not None else ""
        title.set_text(f"{shown}   t = {t - t0:5.1f} s")
        return dots, rings, title

    anim = FuncAnimation(fig, draw, frames=len(frames), blit=False)
    out.parent.mkdir(parents=True, exist_ok=True)
    writer = PillowWriter(fps=fps) if suffix == ".gif" else FFMpegWriter(fps=fps)
    anim.save(out, writer=writer)
    plt.close(fig)
    return out


def _pair(c: ClosestPair | None, names: dict[int, str], when: str) -> str:
    return "-" if c is None else (f"{c.distance_m:.2f} m ({names.get(c.sysids[0])} & {names.get(c.sysids[1])} "
                                  f"at {when} {c.t:.1f} s)")


def print_truth(console: Any, rec: MissionRecord, path: Path, names: dict[int, str]) -> None:
    """The tracking table and closest pair again from the simulator's ground truth at `path`, and how far
    PX4's estimate, which the ground station flew by, was from it."""
    truth = load_truth(path, rec)
    true = with_truth(rec, truth)
    print_errors(console, tracking_errors(true), names, true_touchdowns(rec, truth), tracking_allowance(rec),
                 source=f"ground truth of {path.name}")
    off = estimate_errors(rec, truth)
    if off:
        worst = max(off, key=lambda sid: off[sid][1])
        console.print(f"estimate off the truth in the air: mean {min(m for m, _ in off.values()):.2f}-"
                      f"{max(m for m, _ in off.values()):.2f} m a vehicle, worst {off[worst][1]:.2f} m "
                      f"({names.get(worst, worst)})", highlight=False)
    console.print(f"closest pair, true: {_pair(closest_flown(true), names, 't')}", highlight=False)


def replay_report(path: Path, *, out: Path | None, plots: bool, animation: Path | None, fps: float,
                  console: Any, truth: Path | None = None) -> list[TrackingError]:
    """`clipswarm-gcs replay`: what the record holds, its tracking errors, plots and animation; from the ground
    truth too, `truth` or the `truth.txt.gz` beside the record."""
    rec = MissionRecord.load(path)
    truth = truth or truth_beside(rec)
    for note in rec.notes:
        console.print(f"note: {note}; replaying up to the cut", style="yellow")
    outcome = rec.end["outcome"] if rec.end else "unknown (record cut off)"
    meta = rec.header.get("meta", {})
    console.print(f"{rec.path}: {meta.get('command', 'mission')} {meta.get('prompt', '')!r}, outcome {outcome}, "
                  f"{len(rec.sysids)} vehicles, {sum(len(s) for s in rec.setpoints.values())} setpoints, "
                  f"{sum(len(r) for f in rec.telemetry.values() for r in f.values())} telemetry samples")
    for e in rec.events:
        if e["what"] in TOLD_EVENTS and e["what"] != "touchdown":  # touchdowns: in the table below
            who = f"vehicle {e['sysid']}" if e.get("sysid") is not None else "fleet"
            detail = ", ".join(f"{k}={v}" for k, v in e["detail"].items())
            console.print(f"  t={e['t']:7.2f}  {e['what']:<14} {who}: {detail}", highlight=False)
    errors = tracking_errors(rec)
    names = {v["sysid"]: v["name"] for v in (rec.plan or {}).get("vehicles", [])}
    print_errors(console, errors, names, touchdowns(rec), tracking_allowance(rec))
    shown = lights_shown(rec)
    if shown:
        colours = list(dict.fromkeys(c.name for changes in shown.values() for _, c in changes))
        console.print(f"lights: {sum(map(len, shown.values()))} changes acknowledged by {len(shown)} vehicles "
                      f"({', '.join(colours)})", highlight=False)
    if rec.plan:
        plan = Plan.from_dict(rec.plan)
        console.print(f"closest pair: planned {_pair(closest_planned(plan), names, 'plan t')}, flown "
                      f"{_pair(closest_flown(rec, plan), names, 't')}; min_separation "
                      f"{plan.limits['min_separation']:g} m", highlight=False)
    if truth is not None:
        print_truth(console, rec, truth, names)
    out_dir = out or rec.path.parent / "replay"
    if plots:
        files = plot_record(rec, out_dir)
        console.print(f"plots: {', '.join(str(f) for f in files)}")
    if animation is not None:
        console.print(f"animation: {animate_record(rec, animation, fps)}")
    return errors
