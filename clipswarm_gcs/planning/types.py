"""`Plan`: the planner's output and the flying stage's input, a plain versioned record.

Frames (see `frames`): every array here is in the **show frame**, ENU metres at the show origin
(x east, y north, z up). Vehicle i's PX4 setpoints are in its own local NED frame, whose origin
is its home (`Plan.homes[i]`, where it booted): use `ned_at` / `ned_trajectory`.

Trajectories are sampled on a uniform grid: sample k is at t = k / sample_hz seconds after the
start of the plan (phase boundaries fall on samples). `state_at(t)` interpolates between samples
with cubic Hermite splines (positions and velocities), exact inside a constant-jerk piece.
Positions and velocities are stored to 0.1 mm and 0.1 mm/s, so a plan reads back bit for bit.

Lights: `light_at(t)` is the one rule every consumer of a plan shares (the Skybrush export,
the plan figure, the replay, the flight): a formation's colour (`formations[k]["colour"]`)
while the fleet flies into it and holds it (`LIT_PHASES`), the neutral dim white elsewhere.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from clipswarm_gcs import __version__
from clipswarm_gcs.colour import NEUTRAL, SHOW_WHITE, Colour
from clipswarm_gcs.documents import load_document
from clipswarm_gcs.errors import UserError
from clipswarm_gcs.frames import enu_to_ned, enu_to_ned_vector
from clipswarm_gcs.planning.safety import SafetyReport

FORMAT = "clipswarm-gcs/plan"
FORMAT_VERSION = 1
DECIMALS = 4
"""Stored precision of positions (m) and velocities (m/s)."""
LIT_PHASES = ("approach", "hold")
"""Phases that show their formation's colour: arriving in the shape and holding it."""


@dataclass
class Phase:
    """A stretch of the plan in which every vehicle does the same kind of thing.

    name: takeoff, transit, approach (into a formation's layer), hold, leave (out to a layer),
    transition (between formations), return, descend (to a low hover over home), land (PX4's,
    from that hover); a show re-formed in flight starts with brake (to a stop on the lines flown)
    and reform (its cruise to the first formation left), and may climb (the whole fleet, over
    lost vehicles, before its return). `formation`: index of the formation flown to or held. `layers`: number of
    layers the move used (1: everyone on the straight line).
    """

    name: str
    t_start: float
    t_end: float
    formation: int | None = None
    layers: int = 1


@dataclass
class Plan:
    """Every vehicle's trajectory for a whole show, with what it was made from and its safety report."""

    vehicles: list[dict[str, Any]]  # per vehicle: index, name, sysid, url, home [e, n, u], active
    formations: list[dict[str, Any]]  # PlacedFormation.to_dict(): prompt, targets (show frame), normal, scale
    assignment: list[list[int]]  # per formation: target index of each vehicle, -1 = not in it (stays down)
    phases: list[Phase]
    sample_hz: float
    positions: np.ndarray  # (T, N, 3) show frame, m
    velocities: np.ndarray  # (T, N, 3) show frame, m/s
    limits: dict[str, Any]
    show: dict[str, Any]
    options: dict[str, Any] = field(default_factory=dict)  # assignment method, repair, layers per move
    fleet: dict[str, Any] = field(default_factory=dict)  # the validated fleet file
    safety: SafetyReport | None = None

    def __post_init__(self) -> None:
        self.positions = np.round(np.asarray(self.positions, float), DECIMALS)
        self.velocities = np.round(np.asarray(self.velocities, float), DECIMALS)
        if self.positions.shape != self.velocities.shape or self.positions.ndim != 3:
            raise ValueError(f"positions {self.positions.shape} and velocities {self.velocities.shape} "
                             "must both be (T, N, 3)")

    # --- who and when ---------------------------------------------------------------------------

    @property
    def names(self) -> list[str]:
        return [v["name"] for v in self.vehicles]

    @property
    def sysids(self) -> list[int]:
        return [v["sysid"] for v in self.vehicles]

    @property
    def homes(self) -> np.ndarray:
        """(N, 3) show-frame homes: each vehicle's NED origin."""
        return np.array([v["home"] for v in self.vehicles], float).reshape(-1, 3)

    @property
    def active(self) -> np.ndarray:
        """(N,) True for vehicles that fly; the others stay on the ground at home."""
        return np.array([v["active"] for v in self.vehicles], bool)

    @property
    def duration(self) -> float:
        return (len(self.positions) - 1) / self.sample_hz

    @property
    def times(self) -> np.ndarray:
        return np.arange(len(self.positions)) / self.sample_hz

    def phase_at(self, t: float) -> Phase:
        for phase in self.phases:
            if t < phase.t_end:
                return phase
        return self.phases[-1]

    # --- lights ---------------------------------------------------------------------------------

    def formation_colour(self, k: int) -> Colour:
        """Formation k's colour; the show's warm white where the plan records none (written before colours,
        or made by hand without its formations)."""
        d = self.formations[k].get("colour") if k < len(self.formations) else None
        return Colour.from_dict(d) if d else SHOW_WHITE

    def light_at(self, t: float) -> Colour:
        """The colour every flying vehicle shows at plan time `t`: its formation's in `LIT_PHASES`, else NEUTRAL."""
        phase = self.phase_at(t)
        if phase.name in LIT_PHASES and phase.formation is not None:
            return self.formation_colour(phase.formation)
        return NEUTRAL

    # --- states ---------------------------------------------------------------------------------

    def _hermite(self, times: np.ndarray, with_acceleration: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Positions, velocities and (if asked) accelerations (S, N, 3) at `times`, from one lookup
        of each time's Hermite segment. Held at the ends: no acceleration outside (0, duration)."""
        dt = 1.0 / self.sample_hz
        t_in = np.asarray(times, float)
        t = np.clip(t_in, 0.0, self.duration)
        k = np.minimum((t * self.sample_hz).astype(int), max(len(self.positions) - 2, 0))
        k1 = np.minimum(k + 1, len(self.positions) - 1)
        u = (t - k * dt)[:, None, None] / dt
        p0, p1 = self.positions[k], self.positions[k1]
        m0, m1 = self.velocities[k] * dt, self.velocities[k1] * dt
        u2, u3 = u * u, u * u * u
        pos = (2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * m0 + (-2 * u3 + 3 * u2) * p1 + (u3 - u2) * m1
        vel = ((6 * u2 - 6 * u) * p0 + (3 * u2 - 4 * u + 1) * m0 + (-6 * u2 + 6 * u) * p1 + (3 * u2 - 2 * u) * m1) / dt
        if not with_acceleration:
            return pos, vel, None
        acc = ((12 * u - 6) * p0 + (6 * u - 4) * m0 + (6 - 12 * u) * p1 + (6 * u - 2) * m1) / (dt * dt)
        return pos, vel, np.where(((t_in > 0.0) & (t_in < self.duration))[:, None, None], acc, 0.0)

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (S, N, 3), show frame, at `times` (S,) s; held at the ends."""
        pos, vel, _ = self._hermite(times, with_acceleration=False)
        return pos, vel

    def state_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (N, 3) in the show frame at time `t` (s since the plan start)."""
        pos, vel = self.sample(np.array([t]))
        return pos[0], vel[0]

    def ned_at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each vehicle's setpoint at `t` in its own PX4 local NED (origin: its home): (N, 3) m, m/s, m/s^2.

        The acceleration is exact inside a constant-jerk piece of the plan (ruckig's)."""
        pos, vel, acc = (x[0] for x in self._hermite(np.array([t]), with_acceleration=True))
        return enu_to_ned(pos, self.homes), enu_to_ned_vector(vel), enu_to_ned_vector(acc)

    def ned_trajectory(self, vehicle: int) -> tuple[np.ndarray, np.ndarray]:
        """One vehicle's stored samples (T, 3) in its local NED frame: positions (m), velocities (m/s)."""
        return (enu_to_ned(self.positions[:, vehicle], self.homes[vehicle]),
                enu_to_ned_vector(self.velocities[:, vehicle]))

    # --- files ----------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT, "version": FORMAT_VERSION, "created_by": f"clipswarm-gcs {__version__}",
            "frames": {"show": "ENU metres at the show origin: x east, y north, z up",
                       "ned": "per vehicle: x north, y east, z down, metres, origin at the vehicle's home"},
            "vehicles": self.vehicles, "formations": self.formations, "assignment": self.assignment,
            "phases": [asdict(p) for p in self.phases], "limits": self.limits, "show": self.show,
            "options": self.options, "fleet": self.fleet,
            "safety": self.safety.to_dict() if self.safety else None,
            "trajectories": {
                "sample_hz": self.sample_hz, "samples": len(self.positions),
                "layout": "per vehicle: position [[east, north, up], ...] m, velocity [[ve, vn, vu], ...] m/s",
                "vehicles": [{"name": v["name"], "position": self.positions[:, i].tolist(),
                              "velocity": self.velocities[:, i].tolist()} for i, v in enumerate(self.vehicles)],
            },
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Plan":
        if d.get("format") != FORMAT:
            raise UserError(f"not a clipswarm-gcs plan (no 'format': '{FORMAT}')")
        if d.get("version") != FORMAT_VERSION:
            raise UserError(f"plan version {d.get('version')} is not {FORMAT_VERSION}; re-run `clipswarm-gcs plan`")
        traj = d["trajectories"]
        n, t = len(d["vehicles"]), traj["samples"]
        pos = np.array([v["position"] for v in traj["vehicles"]], float).reshape(n, t, 3).transpose(1, 0, 2)
        vel = np.array([v["velocity"] for v in traj["vehicles"]], float).reshape(n, t, 3).transpose(1, 0, 2)
        return cls(vehicles=d["vehicles"], formations=d["formations"], assignment=d["assignment"],
                   phases=[Phase(**p) for p in d["phases"]], sample_hz=traj["sample_hz"], positions=pos,
                   velocities=vel, limits=d["limits"], show=d["show"], options=d.get("options", {}),
                   fleet=d.get("fleet", {}),
                   safety=SafetyReport.from_dict(d["safety"]) if d.get("safety") else None)

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_dict(), separators=(",", ":")))
        return path

    @classmethod
    def load(cls, path: str | Path) -> "Plan":
        return load_document(path, "plan file", "run `clipswarm-gcs plan` first", cls.from_dict)
