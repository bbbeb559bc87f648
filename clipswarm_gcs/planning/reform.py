"""A show re-formed when vehicles drop out: the formations re-drawn for those left, planned from where they are.

When vehicles are lost in flight (or fail before take-off) the others go on with the show if
at least `show.min_vehicles` are left: every formation still to come (the one the fleet is
flying into or holding, and each later one) is re-laid evenly on its own outline for the
vehicles left (`layout.relaid`), re-assigned, and flown to with new jerk-limited moves from
where the vehicles are now (`plan_show` with airborne starts). Past the last formation the new
plan flies straight home.

A vehicle lost in the air comes down below where it was lost: the new plan is checked against a
keep-out column under each (`safety.in_keep_out`) while it can still be coming down
(`safety.column_ends`), and against its footprint on the ground after that; its cruises take
layers that keep out of the columns (`planner.choose_layers`), and a move that cannot waits for
them to be down (`planner.wait_for_columns`). A vehicle whose home a lost one will stand on lands
at a home a lost vehicle left free. Where the plan still fails its check, other ways are tried in
turn, the first that passes wins (`_strategies`). No formation point may lie in a column. A shape
that one cuts is moved along its normal until none does, a vertical one in depth, a horizontal one
up: seen from the audience it stays where it was, whole. Where no such move clears it (the
ceiling, the geofence) the points inside are left out rather than the shape turned, so the
audience keeps seeing it where it was, dark only around the lost lights: laid for that many more
vehicles, the rest of the outline stays as evenly lit as without the columns.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from time import perf_counter

import numpy as np

from clipswarm_gcs.errors import UserError
from clipswarm_gcs.fleet_file import FleetConfig
from clipswarm_gcs.formation.layout import (ON_OUTLINE, LayoutError, distance_to_outline, formation_outline,
                                            outline_unit, relaid)
from clipswarm_gcs.formation.types import Formation
from clipswarm_gcs.planning.geometry import UP, PlacedFormation, place_formation, required_spacing
from clipswarm_gcs.planning.assign import METHODS, assign
from clipswarm_gcs.planning.planner import PlanOptions, plan_show
from clipswarm_gcs.planning.safety import in_keep_out, on_footprint
from clipswarm_gcs.planning.types import Plan
from clipswarm_gcs.polygon import points_in_polygon

LAYOUT_TRIES = 6
"""Layouts tried per formation, each for more vehicles in the share the last one left clear of keep-out columns."""
MOVE_STEPS = 4
"""Most layer spacings a shape is moved along its normal to clear the lost vehicles' columns."""
SHAPE_PHASES = ("approach", "hold")
"""Phases in which the fleet is in its formation's plane: a re-formed plan leaves along that plane's normal."""


@dataclass(frozen=True)
class Reform:
    """A re-formed show: the plan for the vehicles left, or why there is none that may fly.

    `formations`: indices (into the formations given) of those the new plan flies, in its order;
    `assignment`: the new plan's, per formation the target of each vehicle; `timings`: seconds
    per stage (layout, assignment, trajectories, safety). `reason` is empty when the plan may fly.
    """

    plan: Plan | None
    formations: list[int]
    timings: dict[str, float]
    reason: str = ""
    assignment: list[list[int]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.plan is not None and not self.reason


def remaining(plan: Plan, t: float) -> tuple[list[int], np.ndarray]:
    """The formations still to fly at plan time `t` and the direction to leave the vehicles' positions along.

    In the take-off, transit, approach or hold of formation k, or in the leave and transition
    towards it, that is k and every later one (k's hold again in full); in the way home, none.
    The direction is the normal of the shape the fleet is in (approaching or holding it, or
    leaving it), up elsewhere.
    """
    phase = plan.phase_at(t)
    kept = [] if phase.formation is None else list(range(phase.formation, len(plan.formations)))
    if phase.name in SHAPE_PHASES:
        return kept, np.asarray(plan.formations[phase.formation]["normal"], float)
    if phase.name == "leave":
        left = [p.formation for p in plan.phases if p.name in SHAPE_PHASES and p.t_end <= phase.t_start]
        if left:
            return kept, np.asarray(plan.formations[left[-1]]["normal"], float)
    return kept, UP


def reform(plan: Plan, formations: Sequence[Formation], t: float, flying: Sequence[int], positions: np.ndarray,
           velocities: np.ndarray, dropped: Mapping[int, np.ndarray], fleet: FleetConfig,
           options: PlanOptions = PlanOptions()) -> Reform:
    """The show re-formed at plan time `t` of `plan` for the vehicles still `flying` (sysids).

    `formations` are those `plan` flies, in its order (canvas units, as searched); `positions` and
    `velocities` (N, 3) are the flying vehicles' now, rows as `flying`, show frame; `dropped` maps
    every vehicle lost so far to the show-frame position where it was lost. The new plan starts
    there in the air (its first phase is no take-off) and ends over the vehicles' homes in `plan`.
    """
    kept, normal = remaining(plan, t)
    return _replan(plan, formations, kept, flying, np.asarray(positions, float), np.asarray(velocities, float),
                   normal, dropped, fleet, options)


def reform_on_ground(plan: Plan, formations: Sequence[Formation], ready: Sequence[int], fleet: FleetConfig,
                     options: PlanOptions = PlanOptions()) -> Reform:
    """The show for the vehicles `ready` (sysids) to take off when the others of `plan` failed before it
    (preflight, arming, take-off): the whole show from their homes, every formation re-laid for them."""
    rows = {s: i for i, s in enumerate(plan.sysids)}
    homes = plan.homes
    grounded = {s: homes[i] for s, i in rows.items() if s not in set(ready)}
    return _replan(plan, formations, list(range(len(formations))), ready, homes[[rows[s] for s in ready]], None,
                   None, grounded, fleet, options)


def _replan(plan: Plan, formations: Sequence[Formation], kept: list[int], sysids: Sequence[int], starts: np.ndarray,
            velocities: np.ndarray | None, airborne: np.ndarray | None, dropped: Mapping[int, np.ndarray],
            fleet: FleetConfig, options: PlanOptions) -> Reform:
    """Re-lay the `kept` formations for `sysids`, plan them from `starts` and check the plan."""
    timings = {"layout": 0.0}
    if kept and len(sysids) < fleet.show.min_vehicles:
        return Reform(None, kept, timings, f"{len(sysids)} vehicles left, fewer than show.min_vehicles "
                                           f"{fleet.show.min_vehicles}")
    columns = np.array([dropped[s] for s in sorted(dropped)], float).reshape(-1, 3)
    config = _fleet_of(fleet, plan, sysids)
    t0 = perf_counter()
    try:
        shapes = [_placed(formations[k], len(sysids), config, columns) for k in kept]
    except (LayoutError, UserError) as err:
        return Reform(None, kept, timings, f"the formations cannot be re-drawn for {len(sysids)} vehicles: {err}")
    timings["layout"] = perf_counter() - t0
    home_of = dict(zip(plan.sysids, plan.homes))
    landings = _landings(config.homes(), np.array([home_of[s] for s in dropped if s in home_of]).reshape(-1, 3),
                         columns, fleet)
    first: Reform | None = None
    for method, normal in _strategies(options, airborne, shapes, starts, config):
        tried: dict[str, float] = {}
        try:
            new = plan_show(config, shapes, replace(options, assignment=method), starts=starts,
                            velocities=velocities, timings=tried, airborne=normal, keep_out=columns,
                            landings=landings)
        except UserError as err:
            return Reform(None, kept, timings, f"the re-formed show cannot be planned: {err}")
        for stage, seconds in tried.items():
            timings[stage] = timings.get(stage, 0.0) + seconds
        result = Reform(new, kept, timings, _failed(new), new.assignment)
        if result.ok:
            return result
        first = first or result
    assert first is not None
    return first


def _landings(homes: np.ndarray, left: np.ndarray, columns: np.ndarray, fleet: FleetConfig) -> np.ndarray:
    """Where each vehicle lands: its home, or, where a lost vehicle will stand within the footprint
    (`safety.on_footprint`) of it, the nearest of the homes the lost vehicles `left` that none stands on.
    Homes are laid out `checked_separation` apart, so landing at one of them keeps that distance."""
    if not len(columns) or not len(left):
        return homes
    blocked = np.flatnonzero(on_footprint(homes, columns, fleet.limits)[0].any(axis=1))
    free = left[~on_footprint(left, columns, fleet.limits)[0].any(axis=1)]
    if not len(blocked) or not len(free):
        return homes
    moved = blocked[:len(free)]
    target = assign(free, homes[moved])  # each blocked home gets the free one nearest overall
    landings = homes.copy()
    landings[moved[target[target >= 0]]] = free[target >= 0]
    return landings


def _strategies(options: PlanOptions, airborne: np.ndarray | None, shapes: list[PlacedFormation],
                starts: np.ndarray, fleet: FleetConfig) -> list[tuple[str, np.ndarray | None]]:
    """The ways to plan the re-formed show, tried in turn until one passes its check: the assignment
    asked for, then the other; leaving along the normal of the shape the fleet is in (up between
    shapes), then along that of the shape it flies to. Between two shapes in one plane (a transition
    of upright shapes) the fleet still lies in that plane: leaving up, vehicles on different layers
    rise past each other, leaving along the plane's normal keeps every pair as far apart as it is."""
    methods = [options.assignment, *(m for m in METHODS if m != options.assignment)]
    if airborne is None:
        return [(m, None) for m in methods]
    ahead = (shapes[0].targets if shapes else fleet.homes()).mean(axis=0) - starts.mean(axis=0)
    normals: list[np.ndarray] = []
    for normal in (np.asarray(airborne, float), *(s.normal for s in shapes[:1])):
        if normal[2] == 0:  # a vertical shape's normal: leave on the side the fleet goes next, no layer turning back
            normal = normal if normal @ ahead >= 0 else -normal
        if not any(np.allclose(normal, n) for n in normals):
            normals.append(normal)
    return [(m, n) for n in normals for m in methods]


def _placed(formation: Formation, vehicles: int, fleet: FleetConfig, columns: np.ndarray) -> PlacedFormation:
    """`formation` for `vehicles` in the show frame (re-laid on its outline if it has more points), no point
    of it in a keep-out column: moved clear along its normal (`_moved_clear`), or else laid for more vehicles
    and the points in columns left out (of those clear, the ones on the outline first, then the farthest
    from the columns)."""
    show, limits = fleet.show, fleet.limits
    robots = min(vehicles, formation.robots)
    spacing = required_spacing(show, limits) * float(np.ptp(formation.positions, axis=0).max())
    outline = formation_outline(formation.positions, formation.contour) if len(columns) else []
    count = robots
    for _ in range(LAYOUT_TRIES):
        laid = formation if count == formation.robots else relaid(formation, count, spacing)
        placed = place_formation(laid, show, limits)
        inside, across = in_keep_out(placed.targets, columns, limits)
        free = np.flatnonzero(~inside.any(axis=1))
        if len(free) == len(placed.targets):
            return placed
        if len(free) >= robots:  # the lights on the outline first, then those farthest from the columns
            dark = distance_to_outline(laid.positions[free], outline) > ON_OUTLINE * outline_unit(outline)
            keep = np.sort(free[np.lexsort((-across[free].min(axis=1), dark))[:robots]])
            return replace(placed, targets=placed.targets[keep])
        moved = _moved_clear(placed, columns, fleet) if count == robots else None
        if moved is not None:
            return moved
        count = max(count + 1, math.ceil(count * robots / max(len(free), 1)))
    raise LayoutError(f"{formation.prompt!r} keeps {len(free)} of {robots} points clear of the lost vehicles")


def _moved_clear(placed: PlacedFormation, columns: np.ndarray, fleet: FleetConfig) -> PlacedFormation | None:
    """The shape moved along its normal (a vertical one towards the homes first, a horizontal one up) by the
    fewest layer spacings that take every point out of every keep-out column, inside the altitude band and
    the geofence; None if `MOVE_STEPS` do not.

    A column cuts a vertical shape in a strip from its lost light down to the ground, a horizontal one in a
    disc: leaving those points out would darken a third of a diamond that lost its top, or a corner that
    lost two lights. Moved a few metres in depth (up, for a horizontal one) the audience sees the whole shape
    where it was. Its normal then points the way it moved, so that vehicles needing layers queue on the side
    away from the columns.
    """
    limits, step = fleet.limits, fleet.show.layer_spacing * placed.normal
    side = 1.0 if step @ (fleet.homes().mean(axis=0) - placed.targets.mean(axis=0)) >= 0 else -1.0
    fence = None if limits.geofence is None else np.asarray(limits.geofence, float)
    for k in range(1, MOVE_STEPS + 1):
        for sign in (side, -side):
            targets = placed.targets + sign * k * step
            if not in_keep_out(targets, columns, limits)[0].any() and \
                    limits.min_altitude <= targets[:, 2].min() and targets[:, 2].max() <= limits.max_altitude and \
                    (fence is None or points_in_polygon(targets[:, :2], fence).all()):
                return replace(placed, targets=targets, normal=sign * placed.normal)
    return None


def _fleet_of(fleet: FleetConfig, plan: Plan, sysids: Sequence[int]) -> FleetConfig:
    """The fleet file for `sysids` alone, in that order, each at its home in `plan` (where it booted)."""
    home_of = dict(zip(plan.sysids, plan.homes))
    unknown = [s for s in sysids if s not in home_of or s not in fleet.sysids]
    if unknown:
        raise ValueError(f"vehicles {unknown} are not in the plan and the fleet file")
    return fleet.at_homes(home_of, sysids)


def _failed(plan: Plan) -> str:
    """Why the re-formed plan may not fly (its worst keep-out violation first), or ''."""
    violations = plan.safety.violations if plan.safety else []
    if not violations:
        return ""
    first = next((v for v in violations if v.kind in ("keep_out", "footprint")), violations[0])
    more = f" (and {len(violations) - 1} more)" if len(violations) > 1 else ""
    return f"the re-formed plan fails its safety check: {first.describe(plan.names)}{more}"
