"""How faithfully the fake flies: recorded PX4 setpoint streams replayed through its flight model.

Two kinds of real PX4 SITL data are read (tests/data/px4-sitl, see its README):
- mission records (`record.jsonl`) of whole shows flown by `fly`: per vehicle, every
  position + velocity setpoint sent and every NED telemetry sample;
- `response.jsonl`: one vehicle's response to single moves, each run a 20 Hz stream of
  setpoints (position only, + velocity, + acceleration, as its name says) and telemetry.

Each stream is fed, at its recorded send times, into the fake's `Multicopter` (the same
controller, `Airframe` and `DelayLine` the fake autopilot flies), starting from the state
the telemetry shows when the stream starts. The tracking error over time of the fake is
then set against PX4's: worst error and the RMS difference of the two error curves.
"""

from __future__ import annotations

import json
import random
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from clipswarm_gcs.fleet.stream import PlanPath
from clipswarm_gcs.mission.record import MissionRecord, read_maybe_gzipped
from clipswarm_gcs.mission.analysis import errors_along, references
from clipswarm_gcs.planning.types import Plan
from clipswarm_gcs.sitl.fake.dynamics import GRAVITY, NAN, Airframe, ControlParams, DelayLine, Multicopter, Target

STEP_S = 0.01
WORST_TOLERANCE = 0.25  # the fake's worst error within 25 % of PX4's
RMS_TOLERANCE_M = 0.3  # and the two error curves at most 0.3 m apart (RMS)


@dataclass(frozen=True)
class Stream:
    """One vehicle's setpoints and telemetry, local NED.

    setpoints: (k, 10) send time, n, e, d, vn, ve, vd, an, ae, ad (NaN: not sent).
    reference: (k, 3) where the vehicle should be at each send time.
    telemetry: (m, 7) time, n, e, d, vn, ve, vd."""

    name: str
    setpoints: np.ndarray
    reference: np.ndarray
    telemetry: np.ndarray


@dataclass(frozen=True)
class Comparison:
    name: str
    px4_max_m: float
    fake_max_m: float
    rms_diff_m: float

    @property
    def worst_ratio(self) -> float:
        return self.fake_max_m / self.px4_max_m

    @property
    def ok(self) -> bool:
        return abs(self.worst_ratio - 1.0) <= WORST_TOLERANCE and self.rms_diff_m <= RMS_TOLERANCE_M


def fly_stream(stream: Stream, airframe: Airframe = Airframe(), params: ControlParams = ControlParams(),
               step_s: float = STEP_S, rng: random.Random | None = None) -> np.ndarray:
    """The fake's positions (m, 3) at the telemetry times of `stream`, flying its setpoints.

    Without `rng` the mean model flies (no wander): what the comparison with PX4 needs."""
    body = Multicopter(airframe=airframe, rng=rng)
    t_tm = stream.telemetry[:, 0]
    t0 = stream.setpoints[0, 0]
    k0 = min(int(np.searchsorted(t_tm, t0)), len(t_tm) - 1)
    body.pos = stream.telemetry[k0, 1:4].tolist()
    body.vel = stream.telemetry[k0, 4:7].tolist()
    body.vel_int = [airframe.drag * v for v in body.vel]  # in steady flight the integral carries the drag
    body.thrust = [body.vel_int[0], body.vel_int[1], body.vel_int[2] - GRAVITY]
    line = DelayLine(airframe.latency)
    line.push(Target(position=tuple(stream.telemetry[k0, 1:4])), t0 - airframe.latency)  # holding there
    sp = stream.setpoints
    out = np.full((len(t_tm), 3), np.nan)
    i_sp, t = 0, t0
    for k in range(k0, len(t_tm)):
        while t < t_tm[k]:
            while i_sp < len(sp) and sp[i_sp, 0] <= t:
                row = sp[i_sp]
                line.push(Target(tuple(row[1:4]), tuple(row[4:7]), tuple(row[7:10])), row[0])
                i_sp += 1
            dt = min(step_s, t_tm[k] - t)
            t += dt
            body.step(dt, line.at(t), params)
        out[k] = body.pos
    return out


def compare(stream: Stream, airframe: Airframe = Airframe(), params: ControlParams = ControlParams(),
            wander_seeds: int = 0) -> Comparison:
    """PX4's tracking error on `stream` against the fake's, over the stream's span.

    `wander_seeds` = 0: the mean model. Otherwise the fake wanders (seeded 0, 1, ...) and what
    is compared is its expected error curve (the mean over the seeds) and its mean worst error:
    PX4's own wander is one draw of a random process, the model predicts its distribution."""
    ref_sp = np.column_stack([stream.setpoints[:, :1], stream.reference])
    px4_err, inside = errors_along(ref_sp, stream.telemetry[:, :4])
    rngs = [random.Random(seed) for seed in range(wander_seeds)] or [None]
    flown = [fly_stream(stream, airframe, params, rng=rng) for rng in rngs]
    curves = [errors_along(ref_sp, np.column_stack([stream.telemetry[:, 0], f]))[0][inside] for f in flown]
    px4_err = px4_err[inside]
    fake_err = np.mean(curves, axis=0)
    rms = float(np.sqrt(np.mean((px4_err - fake_err) ** 2)))
    return Comparison(stream.name, float(px4_err.max()), float(np.mean([c.max() for c in curves])), rms)


# --- the data -------------------------------------------------------------------------------------


def _sent_parts(run: str) -> tuple[bool, bool]:
    """(velocity sent, acceleration sent), from a response run's name."""
    if "position only" in run or "step" in run:
        return False, False
    return "velocity" in run, "acceleration" in run


def response_streams(path: Path) -> list[Stream]:
    """The runs of a `response.jsonl` file, in file order."""
    runs: dict[str, list[dict]] = {}
    for line in read_maybe_gzipped(path).decode().splitlines():
        row = json.loads(line)
        runs.setdefault(row["run"], []).append(row)
    out = []
    for name, rows in runs.items():
        with_vel, with_acc = _sent_parts(name)
        sp = np.array([[r["t"], *r["sp"]] for r in rows], float)
        if not with_vel:
            sp[:, 4:7] = NAN
        if not with_acc:
            sp[:, 7:10] = NAN
        tm = np.array([[r["t"], *r["tm"]] for r in rows], float)
        out.append(Stream(name, sp, np.array([r["ref"] for r in rows], float), tm))
    return out


def record_streams(path: Path) -> Iterator[Stream]:
    """Per vehicle of a mission record: its setpoint stream and NED telemetry."""
    rec = MissionRecord.load(path)
    names = {v["sysid"]: v["name"] for v in (rec.fleet or {}).get("config", {}).get("vehicles", [])}
    for sid, sp in rec.setpoints.items():
        tm = np.asarray(rec.telemetry.get("ned", {}).get(sid, []), float)
        if len(sp) < 2 or len(tm) == 0:
            continue
        setpoints = np.column_stack([sp[:, 0], sp[:, 2:11]])  # older records sent no acceleration: NaN
        end = np.searchsorted(tm[:, 0], sp[-1, 0], side="right")
        yield Stream(f"{path.name} {names.get(sid, sid)}", setpoints, references(rec, sid, sp)[:, 1:], tm[:end, :7])


def shared_records(data: Path) -> list[Path]:
    """The mission record folders of a folder laid out as tests/data/px4-sitl, by name."""
    return sorted(p for p in data.iterdir() if p.is_dir())


def shared_streams(data: Path, records: list[Path] | None = None) -> list[Stream]:
    """Every stream of a folder laid out as tests/data/px4-sitl: the records (or those given), then the
    response runs."""
    out: list[Stream] = []
    for rec in shared_records(data) if records is None else records:
        out.extend(record_streams(rec))
    for name in ("response.jsonl", "response.jsonl.gz"):
        if (data / name).is_file():
            out.extend(response_streams(data / name))
    return out


def record_comparison(path: Path, airframe: Airframe = Airframe(), wander_seeds: int = 0) -> Comparison:
    """A whole record: PX4's worst tracking error over all its vehicles against the fake's (each vehicle's
    worst averaged over the seeds, then the worst vehicle), and the worst RMS difference of a vehicle."""
    rows = [compare(s, airframe, wander_seeds=wander_seeds) for s in record_streams(path)]
    return Comparison(path.name, max(r.px4_max_m for r in rows), max(r.fake_max_m for r in rows),
                      max(r.rms_diff_m for r in rows))


def fidelity_table(mean: list[Comparison], wander: list[Comparison]) -> str:
    """A Markdown table for the README: each stream against the mean model and the wandering one."""
    lines = ["| stream | PX4 worst (m) | mean model: worst (m) | / PX4 | RMS diff (m) | ok "
             "| wandering: worst (m) | / PX4 | RMS diff (m) | ok |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for m, w in zip(mean, wander):
        cells = [f"{c.fake_max_m:.2f} | {c.worst_ratio:.2f} | {c.rms_diff_m:.2f} | {'yes' if c.ok else '**no**'}"
                 for c in (m, w)]
        lines.append(f"| {m.name} | {m.px4_max_m:.2f} | {cells[0]} | {cells[1]} |")
    return "\n".join(lines)



def plan_streams(plan: Plan, drag: float, lead_s: float = 0.0, rate_hz: float = 20.0,
                 telemetry_hz: float = 30.0) -> list[Stream]:
    """Each flying vehicle's offboard stretch of a plan as the fleet manager streams it.

    Setpoints at `rate_hz` with the acceleration feed-forward (plus `drag` times the velocity), taken
    `lead_s` ahead of the reference (up to the plan's last hover), as `fleet.stream` sends them; the
    reference is the plan itself. The fake is then flown on them exactly as on PX4's records."""
    path = PlanPath(plan)
    t_sp = np.arange(path.start, path.end, 1.0 / rate_hz)
    t_tm = np.arange(path.start, path.end, 1.0 / telemetry_hz)
    states = [path.ned_state(min(t + lead_s, path.end)) for t in t_sp]
    pos = np.stack([s[0] for s in states], 1)  # (N, k, 3)
    vel = np.stack([s[1] for s in states], 1)
    acc = np.stack([s[2] for s in states], 1) + drag * vel
    ref = np.stack([path.ned_state(t)[0] for t in t_sp], 1)
    out = []
    for i, sid in enumerate(path.sysids):
        at_tm = np.stack([np.interp(t_tm, t_sp, ref[i, :, k]) for k in range(3)], 1)
        telemetry = np.column_stack([t_tm, at_tm, np.zeros_like(at_tm)])  # only the first row (at rest) is used
        out.append(Stream(f"{plan.names[plan.sysids.index(sid)]}", np.column_stack([t_sp, pos[i], vel[i], acc[i]]),
                          ref[i], telemetry))
    return out
