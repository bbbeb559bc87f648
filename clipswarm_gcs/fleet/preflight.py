"""Preflight: is every vehicle ready to arm, and where does each one really stand?

A vehicle is ready when its telemetry is fresh, its estimator has local and global position
and a home, PX4's pre-arm checks pass, its battery is above the minimum, it is on the ground
and disarmed, it is the only autopilot answering as its sysid (`identity.py`), and (with a
geodetic show origin) it stands near its home in the fleet file.
Where it stands, in the show frame, is the planner's input (`StartState`).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from clipswarm_gcs.fleet.options import FlightOptions
from clipswarm_gcs.fleet.vehicle import VehicleState
from clipswarm_gcs.fleet_file import FleetConfig
from clipswarm_gcs.frames import geodetic_to_enu, ned_to_enu


@dataclass
class PreflightCheck:
    sysid: int
    name: str
    problems: list[str] = field(default_factory=list)
    battery_pct: float | None = None
    home_offset_m: float | None = None
    misconfigured: bool = False
    """A problem of the fleet's setup, not of the vehicle (two autopilots answering as its sysid): the show
    does not go on without it, whatever the policy, since what is sent to it reaches a stranger too."""

    @property
    def ok(self) -> bool:
        return not self.problems


@dataclass
class StartState:
    """Where the vehicles really are, in the show frame, read after connecting."""

    sysids: list[int]
    origins: np.ndarray  # (N, 3) each vehicle's NED origin (where it booted), show frame
    positions: np.ndarray  # (N, 3) where each one stands now, show frame


async def wait_until_ready(states: Sequence[VehicleState], config: FleetConfig, options: FlightOptions,
                           clock: Callable[[], float], check_interrupt: Callable[[], None]) -> list[PreflightCheck]:
    """Check every vehicle until all pass or the preflight timeout; `check_interrupt` may raise to stop."""
    deadline = clock() + options.preflight_timeout_s
    while True:
        checks = [check_vehicle(s, config, options, clock()) for s in states]
        if all(c.ok for c in checks) or clock() > deadline:
            return checks
        check_interrupt()
        await asyncio.sleep(0.2)


def check_vehicle(s: VehicleState, config: FleetConfig, options: FlightOptions, now: float) -> PreflightCheck:
    c = PreflightCheck(s.sysid, s.name, battery_pct=s.battery_pct)
    if s.link_age(now) > options.link_timeout_s:
        c.problems.append("no telemetry")
    if not s.local_ok:
        c.problems.append("local position not ok")
    if not s.global_ok:
        c.problems.append("global position not ok")
    if not s.home_ok or s.home is None:
        c.problems.append("no home position")
    if not s.armable:
        c.problems.append("not armable (pre-arm checks fail)")
    if s.battery_pct is None:
        c.problems.append("no battery report")
    elif s.battery_pct < options.min_battery_pct:
        c.problems.append(f"battery {s.battery_pct:.0f}% below {options.min_battery_pct:.0f}%")
    if s.ned is None or s.global_pos is None:
        c.problems.append("no position yet")
    elif s.identity.duplicate is not None:
        c.problems.append(s.identity.duplicate.describe(s.sysid))
        c.misconfigured = True
    elif not s.identity.settled:
        c.problems.append("not heard long enough to know it is the only autopilot with its sysid")
    if s.armed:
        c.problems.append("already armed")
    if s.airborne:
        c.problems.append("in the air")
    if s.ned is not None and s.global_pos is not None and config.show.origin is not None \
            and s.identity.duplicate is None:  # with two, the last position is either one's
        home = config.homes()[config.sysids.index(s.sysid)]
        c.home_offset_m = float(np.linalg.norm(start_of(s, config)[1][:2] - home[:2]))
        if c.home_offset_m > options.home_tolerance_m:
            c.problems.append(f"stands {c.home_offset_m:.1f} m from its home in the fleet file")
    return c


def start_of(s: VehicleState, config: FleetConfig) -> tuple[np.ndarray, np.ndarray]:
    """(NED origin, position) of a vehicle in the show frame, from its GPS and local position; a vehicle
    with no position yet (it failed preflight, and stays on the ground) at its home in the fleet file."""
    if s.ned is None:
        home = config.homes()[config.sysids.index(s.sysid)]
        return home, home.copy()
    o = config.show.origin
    if o is not None and s.global_pos is not None:
        lat, lon, amsl, _ = s.global_pos
        here = geodetic_to_enu(lat, lon, amsl, (o.lat, o.lon, o.alt))
        origin = here - ned_to_enu(np.asarray(s.ned), np.zeros(3))
    else:  # no geodetic anchor: trust the fleet file's homes as the NED origins
        origin = config.homes()[config.sysids.index(s.sysid)]
        here = ned_to_enu(np.asarray(s.ned), origin)
    return origin, here


def start_state(states: Sequence[VehicleState], config: FleetConfig) -> StartState:
    """The vehicles' real origins and positions (show frame): the planner's input."""
    pairs = [start_of(s, config) for s in states]
    return StartState(sysids=[s.sysid for s in states], origins=np.array([p[0] for p in pairs]),
                      positions=np.array([p[1] for p in pairs]))
