"""Formations -> Plan: takeoff, transit, hold, transitions, return and landing, checked.

A show flies the fleet from its start positions (the homes on the ground, or wherever the
vehicles are when re-planning) through each formation and back home. Every move between two
configurations (ground -> formation, formation -> formation, formation -> home) has three
synchronised phases:

1. leave (`takeoff` from the ground): each vehicle moves along its start's normal to its cruise
   start. From the ground that is straight up, to the altitude of its target plus its layer;
   from starts in the air (a show re-formed in flight) along the normal of the shape the fleet
   is in, by its layer alone.
2. cruise (`transit`, `transition`, `return`; `reform` from starts in the air): every vehicle on
   its straight line, one common jerk-limited profile (CAPT), all arriving together.
3. arrive (`approach`, `descend`): along the goal's normal into the goal.

The way home ends in a `descend` straight down to a low hover `LAND_HOVER_M` over each home,
still under offboard and no faster than `LAND_DESCENT_M_S`, and a last `land` phase from there
to the ground, which PX4's land mode flies once the vehicle has settled on the hover (PX4 lands
where it starts; started higher up from a vehicle still catching up with its setpoint, it
touched down metres from home).

The normal of the ground and of a horizontal shape is up; that of a vertical shape is its
heading (vehicles queue behind it). Moving along a plane's normal keeps every pair exactly as
far apart as in that plane, so phases 1 and 3 are safe whenever homes and shape points are
`limits.checked_separation` apart (min_separation plus each vehicle's tracking allowance, which
the fleet file and `geometry` enforce). In phase 2 each pair's relative motion is a straight
line, so its closest approach is computed exactly for every pair; vehicles that would come too
close are moved to other layers, `layer_spacing` apart along the normals, each to the lowest
layer whose cruise clears every vehicle already placed (exact test). For horizontal shapes a
free layer always exists, as layers k apart stay k * layer_spacing apart vertically all through
the cruise. Whatever the planner did, the sampled plan then goes through the independent safety
check (`safety.check`).

Re-planned in flight, the fleet first brakes on the lines it flies (one common profile, so every
pair's relative motion stays a straight line), and keeps out of the columns below vehicles that
were lost while they stand (`safety.column_ends`): cruises take layers that avoid them, the way
home first climbs over them; a move that still enters one waits until it is down.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from time import perf_counter

import numpy as np

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet_file import FleetConfig, Limits
from clipswarm_gcs.formation.types import Formation
from clipswarm_gcs.planning.assign import METHODS, Method, assign
from clipswarm_gcs.planning.geometry import UP, PlacedFormation, place_formation
from clipswarm_gcs.planning.safety import check, column_distance, column_ends
from clipswarm_gcs.planning.trajectory import Motion, brake, capt_move, hold, line_moves
from clipswarm_gcs.planning.types import Phase, Plan

MAX_LAYERS = 12
"""Layers tried per vehicle before leaving a conflict to the safety check (a vehicle takes the lowest
that clears, so more only matter where fewer would fail: a re-formed show coming home from a shape
moved clear of a lost vehicle's column over the launch area needed ten)."""
MARGIN = 0.01
"""Metres added to the checked separation when looking for conflicts, so rounding cannot tip a pair
under it."""
LAND_HOVER_M = 1.2
"""Height (m) over its home of the hover each vehicle descends to before PX4 lands it."""
LAND_DESCENT_M_S = 1.0
"""Fastest descent (m/s) to that hover and on to the ground, as PX4's own landing (MPC_Z_V_AUTO_DN):
PX4 flies no descent faster than MPC_Z_VEL_MAX_DN (1.5 m/s by default) whatever
`limits.max_speed_down` allows, and a long descent at that limit falls ever further behind."""


@dataclass(frozen=True)
class PlanOptions:
    assignment: Method = "sum"  # "sum": min total squared distance; "bottleneck": min longest flight first
    repair: bool = True  # put vehicles whose straight moves would pass too close on separate layers

    def __post_init__(self) -> None:
        if self.assignment not in METHODS:
            raise UserError(f"unknown assignment {self.assignment!r}; use one of: {', '.join(METHODS)}")


def closest_approach(a: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Closest distance of relative motions a + beta * d, beta in [0, 1]; (..., 3) -> (...)."""
    dd = np.einsum("...k,...k->...", d, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        beta = np.where(dd > 0, np.clip(-np.einsum("...k,...k->...", a, d) / dd, 0.0, 1.0), 0.0)
    return np.linalg.norm(a + beta[..., None] * d, axis=-1)


def cruise_conflicts(starts: np.ndarray, goals: np.ndarray, min_sep: float, block: int = 256) -> np.ndarray:
    """(P, 2) pairs i < j that pass nearer than `min_sep` when all move on straight lines with one
    common time scaling: their relative position a + beta * (b - a) is a segment, so the closest
    approach is exact, whatever beta(t) is."""
    n = len(starts)
    found = [np.zeros((0, 2), int)]
    for lo in range(0, n, block):
        hi = min(lo + block, n)
        a = starts[lo:hi, None, :] - starts[None, :, :]  # (B, n, 3)
        d = (goals[lo:hi, None, :] - goals[None, :, :]) - a
        i, j = np.nonzero(closest_approach(a, d) < min_sep)
        i += lo
        keep = j > i
        found.append(np.stack([i[keep], j[keep]], axis=1))
    return np.concatenate(found)


def column_crossings(starts: np.ndarray, goals: np.ndarray, columns: np.ndarray, radius: float) -> np.ndarray:
    """(n,) segments from `starts` to `goals` that enter a keep-out column (`column_hits`)."""
    return column_hits(starts, goals, columns, radius).any(axis=1)


def column_hits(starts: np.ndarray, goals: np.ndarray, columns: np.ndarray, radius: float) -> np.ndarray:
    """(n, D): which segments from `starts` to `goals` enter which keep-out column (`safety.in_keep_out`)
    of `radius`, standing below each of `columns` (D, 3) up to `radius` above it. Exact: a segment is
    horizontally inside a column on one interval of its parameter, and its altitude is linear in it.
    A segment that starts inside a column and moves away from it is leaving it, which does not count."""
    a = starts[:, None, :2] - columns[None, :, :2]  # (n, D, 2)
    d = np.broadcast_to((goals - starts)[:, None, :2], a.shape)
    dd, ad = (d * d).sum(-1), (a * d).sum(-1)
    cc = (a * a).sum(-1) - radius**2
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(np.maximum(ad * ad - dd * cc, 0.0))
        lo = np.where(dd > 0, (-ad - root) / dd, np.where(cc < 0, 0.0, np.inf))
        hi = np.where(dd > 0, (-ad + root) / dd, np.where(cc < 0, 1.0, -np.inf))
    lo, hi = np.clip(lo, 0.0, 1.0), np.clip(hi, 0.0, 1.0)
    z0, dz, top = starts[:, None, 2], (goals - starts)[:, None, 2], columns[None, :, 2] + radius
    low = np.minimum(z0 + lo * dz, z0 + hi * dz) <= top
    leaving = (cc < 0) & (ad >= 0) & (z0 <= top)  # inside already, moving out
    return (lo < hi) & low & ~leaving


def choose_layers(starts: np.ndarray, goals: np.ndarray, step_s: np.ndarray, step_g: np.ndarray,
                  moving: np.ndarray, min_sep: float, keep_out: np.ndarray | None = None) -> np.ndarray:
    """A layer per vehicle such that no two cruise segments pass nearer than `min_sep`, nor any through
    a keep-out column around `keep_out` (D, 3) (`column_crossings`, radius `min_sep`).

    Segment i runs from starts[i] + layer * step_s[i] to goals[i] + layer * step_g[i]. Vehicles
    without conflicts keep layer 0; the others, most conflicted first, each take the lowest layer
    whose segment clears every vehicle already placed and every column (exact tests), or, if none
    of MAX_LAYERS does, the one that comes closest (the safety check then reports it).
    """
    n = len(starts)
    layer = np.zeros(n, int)
    pairs = cruise_conflicts(starts, goals, min_sep)
    columns = np.zeros((0, 3)) if keep_out is None else np.asarray(keep_out, float).reshape(-1, 3)
    crossing = column_crossings(starts, goals, columns, min_sep)
    if len(pairs) == 0 and not crossing.any():
        return layer
    degree = np.bincount(pairs.ravel(), minlength=n) + crossing
    involved = np.flatnonzero((degree > 0) & moving)
    placed = np.ones(n, bool)
    placed[involved] = False
    c_s, c_g = starts.copy(), goals.copy()
    for v in involved[np.argsort(-degree[involved], kind="stable")]:
        best = (False, -np.inf, 0)
        for k in range(MAX_LAYERS):
            s, g = starts[v] + k * step_s[v], goals[v] + k * step_g[v]
            gap = closest_approach(s - c_s[placed], (g - c_g[placed]) - (s - c_s[placed])).min(initial=np.inf)
            clear = not column_crossings(s[None], g[None], columns, min_sep)[0]
            best = max(best, (clear, gap, -k))
            if gap >= min_sep and clear:
                break
        layer[v] = -best[2]
        c_s[v], c_g[v] = starts[v] + layer[v] * step_s[v], goals[v] + layer[v] * step_g[v]
        placed[v] = True
    return layer


@dataclass(frozen=True)
class Move:
    """One move of the whole fleet: leave -> cruise -> arrive, and the layer of each vehicle."""

    leave: Motion
    cruise: Motion
    arrive: Motion
    layers: np.ndarray  # (n,) int


def layered_move(starts: np.ndarray, goals: np.ndarray, limits: Limits, *, dt: float, layer_spacing: float,
                 start_normal: np.ndarray, goal_normal: np.ndarray, start_offset: np.ndarray | None = None,
                 goal_offset: np.ndarray | None = None, moving: np.ndarray | None = None, repair: bool = True,
                 velocities: np.ndarray | None = None, arrive_limits: Limits | None = None,
                 keep_out: np.ndarray | None = None) -> Move:
    """Move vehicles from `starts` to `goals` (n, 3), both in the show frame, in three phases.

    Cruise endpoints: starts + (start_offset + layer * layer_spacing) * start_normal, and the same
    at the goal side. Vehicles not `moving` stay put (and count as obstacles). `arrive_limits`
    (default `limits`) time the arrival; cruises keep out of the columns below `keep_out`.
    """
    n = len(starts)
    moving = np.ones(n, bool) if moving is None else moving
    n_s, n_g = np.broadcast_to(start_normal, (n, 3)), np.broadcast_to(goal_normal, (n, 3))
    off_s = np.zeros(n) if start_offset is None else start_offset
    off_g = np.zeros(n) if goal_offset is None else goal_offset
    m = moving[:, None]

    c_s = np.where(m, starts + off_s[:, None] * n_s, starts)
    c_g = np.where(m, goals + off_g[:, None] * n_g, starts)
    step_s, step_g = np.where(m, layer_spacing * n_s, 0.0), np.where(m, layer_spacing * n_g, 0.0)
    layer = (choose_layers(c_s, c_g, step_s, step_g, moving, limits.checked_separation + MARGIN, keep_out) if repair
             else np.zeros(n, int))
    c_s, c_g = c_s + layer[:, None] * step_s, c_g + layer[:, None] * step_g
    end = np.where(m, goals, starts)
    return Move(leave=line_moves(starts, c_s, limits, dt, velocities),
                cruise=capt_move(c_s, c_g, limits, dt),
                arrive=line_moves(c_g, end, arrive_limits or limits, dt), layers=layer)


def over_columns(starts: np.ndarray, hovers: np.ndarray, moving: np.ndarray, keep_out: np.ndarray | None,
                 limits: Limits) -> float:
    """How far (m) the fleet must rise for every vehicle's way home, level to over its home, to pass over
    the keep-out columns it would cross; 0 if none does, or if rising that far would break the ceiling."""
    if keep_out is None or not len(keep_out) or not moving.any():
        return 0.0
    columns = np.asarray(keep_out, float).reshape(-1, 3)
    level = np.column_stack([hovers[:, :2], starts[:, 2]])
    radius = limits.checked_separation + MARGIN
    crossing = column_crossings(starts, level, columns, radius) & moving
    if not crossing.any():
        return 0.0
    height = float((columns[:, 2].max() + radius + MARGIN - starts[crossing, 2]).max())
    return height if starts[moving, 2].max() + height <= limits.max_altitude else 0.0


class Timeline:
    """Phases laid end to end on one sample grid, then sampled into (T, n, 3) arrays."""

    def __init__(self, start: np.ndarray, dt: float):
        self.start, self.dt = start, dt
        self.items: list[tuple[str, Motion, int | None, int]] = []

    def add(self, name: str, motion: Motion, formation: int | None = None, layers: int = 1) -> None:
        if motion.duration > 0:
            self.items.append((name, motion, formation, layers))

    @property
    def duration(self) -> float:
        """Plan time (s) at the end of the phases added so far, on the sample grid."""
        return sum(round(motion.duration / self.dt) for _, motion, _, _ in self.items) * self.dt

    def add_move(self, names: tuple[str, str, str], move: Move, formation: int | None) -> None:
        layers = int(move.layers.max(initial=0)) + 1
        for name, motion in zip(names, (move.leave, move.cruise, move.arrive)):
            self.add(name, motion, formation, layers)

    def sample(self) -> tuple[np.ndarray, np.ndarray, list[Phase]]:
        steps = [round(motion.duration / self.dt) for _, motion, _, _ in self.items]
        n_t = sum(steps) + 1
        pos = np.empty((n_t, *self.start.shape))
        vel = np.zeros_like(pos)
        pos[0] = self.start
        phases, k0 = [], 0
        for (name, motion, formation, layers), s in zip(self.items, steps):
            idx = np.arange(k0, k0 + s + 1)
            pos[idx], vel[idx] = motion.sample((idx - k0) * self.dt)
            phases.append(Phase(name, round(k0 * self.dt, 9), round((k0 + s) * self.dt, 9), formation, layers))
            k0 += s
        return pos, vel, phases


def columns_entered(move: Move, columns: np.ndarray, radius: float, then: np.ndarray | None = None) -> np.ndarray:
    """(D,) which keep-out columns (`column_hits`) any vehicle enters on the legs of `move`, or on from its
    end to `then` (n, 3) if given (the landing after a way home)."""
    corners = [move.leave.base, move.cruise.base, move.arrive.base, move.arrive.end, *([] if then is None else [then])]
    entered = np.zeros(len(columns), bool)
    for a, b in zip(corners, corners[1:]):
        entered |= column_hits(a, b, columns, radius).any(axis=0)
    return entered


def out_of_columns(points: np.ndarray, columns: np.ndarray, radius: float, min_sep: float) -> np.ndarray | None:
    """`points` (n, 3), those inside a keep-out column (`safety.in_keep_out`) moved straight out of it,
    level, to `radius` from the lost vehicle: straight away from it, or else to the nearest of 16 points
    round it, the first from which the moves keep `min_sep` from every other vehicle (exact: straight synchronised moves, `cruise_conflicts`);
    None if one has none."""
    out = points.copy()
    angles = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
    ring = radius * np.column_stack([np.cos(angles), np.sin(angles)])
    for v in np.flatnonzero(_inside(points, columns, radius)):
        d = int(np.argmin(np.linalg.norm(points[v, :2] - columns[:, :2], axis=1)))
        away = points[v, :2] - columns[d, :2]
        straight = columns[d, :2] + radius * away / max(float(np.linalg.norm(away)), 1e-9)
        spots = np.vstack([straight, columns[d, :2] + ring])
        for spot in spots[np.argsort(np.linalg.norm(spots - points[v, :2], axis=1), kind="stable")]:
            trial = out.copy()
            trial[v, :2] = spot
            if not _inside(trial[v:v + 1], columns, radius).any() and \
                    not (cruise_conflicts(points, trial, min_sep) == v).any():
                out = trial
                break
        else:
            return None
    return out


def _inside(points: np.ndarray, columns: np.ndarray, radius: float) -> np.ndarray:
    """(n,) points within `radius` of a column's axis, at most `radius` above its lost vehicle."""
    below = points[:, None, 2] <= columns[None, :, 2] + radius
    return ((column_distance(points, columns) < radius) & below).any(axis=1)


def wait_for_columns(timeline: Timeline, build: Callable[[np.ndarray, np.ndarray], Move], start: np.ndarray,
                     keep_out: np.ndarray | None, limits: Limits, wait: tuple[str, int | None],
                     then: np.ndarray | None = None) -> Move:
    """The move `build` makes from `start` around the keep-out columns still standing when it starts
    (`safety.column_ends`).

    Where it would still enter one (a way home under a lost vehicle, no layer round it, too high to
    climb over), or where the layers round the columns leave two vehicles too close that would not be
    without them, the fleet first holds until those columns are down (a phase named and numbered as
    `wait` gives), and the move is made again round the columns left: better a show that holds a
    while than one that lands everyone. A vehicle that holds inside a column (it flew below the lost
    one) first moves out of it, level (`out_of_columns`); where none keeps clear of the others, the
    move is left as it is to the safety check."""
    columns = np.zeros((0, 3)) if keep_out is None else np.asarray(keep_out, float).reshape(-1, 3)
    ends = column_ends(columns)
    radius = limits.checked_separation + MARGIN

    def too_close(move: Move) -> int:
        return len(cruise_conflicts(move.cruise.base, move.arrive.base, radius))

    while True:
        live = ends > timeline.duration
        move = build(start, columns[live])
        if not live.any():
            return move
        entered = columns_entered(move, columns[live], radius, then)
        if not entered.any():
            if not too_close(move) or too_close(build(start, columns[:0])):
                return move
            entered[:] = True  # the layers round the columns cost the separation: wait for all of them
        out = out_of_columns(start, columns[live], radius + MARGIN, radius)
        if out is None:
            return move  # no way out of the column that keeps clear of the others: no wait
        if not np.array_equal(out, start):
            timeline.add(wait[0], line_moves(start, out, limits, timeline.dt), wait[1])
            start = out
        until = float(ends[live][entered].max())
        timeline.add(wait[0], hold(start, until - timeline.duration, timeline.dt), wait[1])


def plan_show(fleet: FleetConfig, formations: list[Formation | PlacedFormation], options: PlanOptions = PlanOptions(),
              starts: np.ndarray | None = None, velocities: np.ndarray | None = None,
              timings: dict[str, float] | None = None, airborne: np.ndarray | None = None,
              keep_out: np.ndarray | None = None, landings: np.ndarray | None = None) -> Plan:
    """Plan the fleet through `formations` and back home; `starts`/`velocities` (N, 3) default to
    everyone at rest at home (show frame). The returned plan carries its safety report.

    Formations already placed in the show frame (a re-formed show's) are flown as they are.
    `airborne`, for starts in the air (re-planning in flight), is the direction (3,) the fleet
    leaves them along: the normal of the shape it is in, up where it is in none. The plan then
    brakes everyone to a stop on the lines they fly (`brake`, if they move), and its first move
    is `leave`, `reform`, `approach` instead of the take-off; with no formation left it flies
    straight home. `keep_out` (D, 3) are where vehicles were lost: the plan keeps out of the
    columns below them (`safety.check`), its cruises by their layers, its way home by first
    climbing, the fleet as one, over those it would cross (`climb`), or by waiting for them to be down.
    `landings` (N, 3), default the homes, are where the vehicles land (a re-formed show lands one whose
    home a lost vehicle stands on at a home left free). `timings`, if given,
    receives the seconds spent in assignment, trajectories and safety check."""
    clock = timings if timings is not None else {}
    for stage in ("assignment", "trajectories", "safety"):
        clock[stage] = 0.0
    start = perf_counter()
    if not formations and airborne is None:
        raise UserError("no formation to plan; give a prompt or --formation FILE")
    show, limits = fleet.show, fleet.limits
    dt = 1.0 / show.sample_hz
    homes = fleet.homes()
    placed = [f if isinstance(f, PlacedFormation) else place_formation(f, show, limits) for f in formations]
    counts = sorted({len(p.targets) for p in placed})
    if len(counts) > 1:
        raise UserError(f"the formations have {', '.join(map(str, counts))} points; every formation of a show "
                        "needs the same number (search them with the same robot count)")
    current = homes.copy() if starts is None else np.asarray(starts, float)
    if current.shape != homes.shape:
        raise UserError(f"start positions have shape {current.shape}, the fleet needs {homes.shape}")
    n = len(homes)
    timeline = Timeline(current, dt)
    common = dict(dt=dt, layer_spacing=show.layer_spacing, repair=options.repair)

    assignment: list[list[int]] = []
    layers: list[list[int]] = []
    takeoff = airborne is None
    active = np.zeros(n, bool) if takeoff else np.ones(n, bool)
    normal: np.ndarray = UP if takeoff else np.asarray(airborne, float)
    if not takeoff and velocities is not None:  # in the air: stop on the lines flown, then re-form from there
        stop = brake(current, np.asarray(velocities, float), limits, dt)
        timeline.add("brake", stop, 0 if placed else None)
        current = stop.end
    for k, shape in enumerate(placed):
        t0 = perf_counter()
        if k == 0 and takeoff:  # takeoff climbs to each target's altitude, so only the horizontal part is to choose
            target = assign(current[:, :2], shape.targets[:, :2], options.assignment)
            active = target >= 0
        else:
            target = np.full(n, -1)
            target[active] = assign(current[active], shape.targets, options.assignment)
        clock["assignment"] += perf_counter() - t0
        goals = current.copy()
        goals[active] = shape.targets[target[active]]
        if k == 0 and takeoff:
            move = layered_move(current, goals, limits, start_normal=UP, goal_normal=shape.normal,
                                start_offset=np.where(active, goals[:, 2] - current[:, 2], 0.0),
                                moving=active, velocities=velocities, keep_out=keep_out, **common)
            names = ("takeoff", "transit", "approach")
        else:
            move = wait_for_columns(
                timeline, lambda s, live, g=goals, n_s=normal, n_g=shape.normal: layered_move(
                    s, g, limits, start_normal=n_s, goal_normal=n_g, moving=active, keep_out=live, **common),
                current, keep_out, limits, ("wait", k) if k == 0 else ("hold", k - 1))
            names = ("leave", "reform" if k == 0 else "transition", "approach")
        timeline.add_move(names, move, k)
        timeline.add("hold", hold(goals, show.hold, dt), k)
        assignment.append(target.tolist())
        layers.append(move.layers.tolist())
        current, normal = goals, shape.normal

    ground = homes if landings is None else np.asarray(landings, float)
    hover = ground + np.where(active, LAND_HOVER_M, 0.0)[:, None] * UP
    standing = None if keep_out is None else \
        np.asarray(keep_out, float).reshape(-1, 3)[column_ends(keep_out) > timeline.duration]
    height = over_columns(current, hover, active, standing, limits)
    if height > 0:  # the whole fleet rises as one, so no two come nearer, to fly home over the columns
        lifted = current + np.where(active, height, 0.0)[:, None] * UP
        timeline.add("climb", line_moves(current, lifted, limits, dt))
        current = lifted
    landing = limits.model_copy(update={"max_speed_down": min(limits.max_speed_down, LAND_DESCENT_M_S)})
    move = wait_for_columns(
        timeline, lambda s, live: layered_move(s, hover, limits, start_normal=normal, goal_normal=UP,
                                               goal_offset=np.where(active, s[:, 2] - hover[:, 2], 0.0),
                                               moving=active, arrive_limits=landing, keep_out=live, **common),
        current, keep_out, limits, ("hold", len(placed) - 1) if placed else ("wait", None), then=ground)
    timeline.add_move(("leave", "return", "descend"), move, None)
    timeline.add("land", line_moves(hover, ground, landing, dt))
    layers.append(move.layers.tolist())

    positions, vels, phases = timeline.sample()
    vehicles = [{"index": i, "name": v.name, "sysid": v.sysid, "url": v.url,
                 "home": np.round(homes[i], 4).tolist(), "active": bool(active[i])}
                for i, v in enumerate(fleet.vehicles)]
    plan = Plan(vehicles=vehicles, formations=[p.to_dict() for p in placed], assignment=assignment, phases=phases,
                sample_hz=show.sample_hz, positions=positions, velocities=vels,
                limits=limits.model_dump(mode="json"), show=show.model_dump(mode="json"),
                options={"assignment": options.assignment, "repair": options.repair, "layers": layers},
                fleet=fleet.to_dict())
    t0 = perf_counter()
    plan.safety = check(plan.positions, plan.velocities, plan.sample_hz, limits, keep_out)
    clock["safety"] = perf_counter() - t0
    clock["trajectories"] = perf_counter() - start - clock["assignment"] - clock["safety"]
    return plan
