"""The watchdog: what telemetry says is wrong, turned into faults, ten times a second.

A link is lost when telemetry stops (not by MAVSDK's heartbeat-based state: heartbeats come at
1 Hz, so on a lossy link three in a row go missing far more often than 1.5 s of 30 Hz telemetry);
a vehicle following the plan is off track when too far from its setpoint, or out of offboard;
two vehicles, one in the air, are too close below the minimum separation (`separation.py`);
a sysid that two autopilots answer for is a fault too (`identity.py`).
A vehicle further off its setpoint than the tracking allowance the plan kept room for is no
fault (the separation check is what guards the pair), but the plan's margin no longer holds
for it: the first time, a `past_allowance` event says so, into the record and the views.
The watchdog only reports: the flight sequence and the policy act on its faults.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from clipswarm_gcs.fleet.events import FlightSink
from clipswarm_gcs.fleet.flight_state import FlightState
from clipswarm_gcs.fleet.options import FlightOptions
from clipswarm_gcs.fleet.policy import Fault, FaultEvent
from clipswarm_gcs.fleet.separation import SeparationMonitor
from clipswarm_gcs.fleet.vehicle import Status, Vehicle
from clipswarm_gcs.px4 import PARAMS

LOW_BATTERY_PCT = 100 * PARAMS["BAT_LOW_THR"].default
"""Charge (%) below which a flying vehicle is brought down: PX4's own low-battery warning level."""
MODE_GRACE_S = 3.0
"""Modes come with 1 Hz heartbeats: a vehicle is out of offboard only after three agree."""
OFFBOARD_SETTLE_S = 1.0
"""After the plan starts, modes reported this long are not yet held against a vehicle."""


class Watchdog:
    """Watches every connected vehicle; keeps `flight.lost`, reads who is in the show and since when the
    plan is followed from `flight`. A vehicle out of the show (on the ground, or dropped and landing on
    its own) raises no fault of its own but a pair too close, with it in it, still does."""

    def __init__(self, vehicles: Sequence[Vehicle], flight: FlightState, options: FlightOptions,
                 feed: FlightSink, report: Callable[[FaultEvent], None], separation: SeparationMonitor,
                 following: Callable[[], set[int]], allowance: float | None = None) -> None:
        self._vehicles = list(vehicles)
        self._flight = flight
        self._options = options
        self._feed = feed
        self._report = report
        self._separation = separation
        self._following = following
        self._off_since: dict[int, float] = {}
        self._allowance = allowance  # m: the tracking allowance the plan kept setpoints apart for
        self._past_allowance: set[int] = set()  # vehicles already reported past it
        self._low_battery: set[int] = set()  # vehicles already reported low
        self._duplicates: set[int] = set()  # vehicles already reported answered for by two autopilots

    def check(self, now: float) -> None:
        """One look at every vehicle and every pair."""
        show = self._flight.in_show()
        for v in self._vehicles:
            self._watch_identity(v)
            self._watch_battery(v, show)
            lost = self._watch_link(v, now, show)
            if self._flight.following_since is None or lost or v.sysid not in self._following():
                self._off_since.pop(v.sysid, None)
            else:
                self._watch_track(v, now)
        self._watch_separation()

    def _watch_link(self, v: Vehicle, now: float, show: set[int]) -> bool:
        s, sid = v.state, v.sysid
        lost = s.link_age(now) > self._options.link_timeout_s
        if lost and sid not in self._flight.lost:
            self._flight.lost.add(sid)
            s.status = Status.LOST
            self._feed.event("link_lost", sysid=sid, last_heard=round(s.last_heard, 3), last_ned=s.ned)
            if sid in show:  # a grounded, unarmed or dropped vehicle is no new fault
                self._report(FaultEvent(Fault.LINK_LOST, sid, f"silent for {s.link_age(now):.1f} s"))
        elif not lost and sid in self._flight.lost:
            self._flight.lost.discard(sid)
            self._feed.event("link_back", sysid=sid)
        return lost

    def _watch_battery(self, v: Vehicle, show: set[int]) -> None:
        """A vehicle of the show in the air below PX4's low-battery threshold is a fault, once: PX4 only warns
        there (it acts at BAT_CRIT_THR), and a show would rather bring it down than lose it later."""
        s = v.state
        if (s.battery_pct is not None and s.battery_pct < LOW_BATTERY_PCT and s.airborne
                and v.sysid in show and v.sysid not in self._low_battery):
            self._low_battery.add(v.sysid)
            self._report(FaultEvent(Fault.LOW_BATTERY, v.sysid, f"battery {s.battery_pct:.0f} %, below "
                                    f"{LOW_BATTERY_PCT:g} %"))

    def _watch_identity(self, v: Vehicle) -> None:
        duplicate = v.state.identity.duplicate
        if duplicate is not None and v.sysid not in self._duplicates:
            self._duplicates.add(v.sysid)
            text = duplicate.describe(v.sysid)
            if v.sysid in self._flight.flying:  # nothing is sent to the others
                self._report(FaultEvent(Fault.DUPLICATE_SYSID, v.sysid, text))
            else:
                self._feed.event("duplicate_sysid", sysid=v.sysid, detail=text)

    def _watch_track(self, v: Vehicle, now: float) -> None:
        since = self._flight.following_since
        assert since is not None
        s, o = v.state, self._options
        if (self._allowance is not None and s.error_m is not None and s.error_m > self._allowance
                and v.sysid not in self._past_allowance):
            self._past_allowance.add(v.sysid)
            self._feed.event("past_allowance", sysid=v.sysid, error_m=round(s.error_m, 3), allowance_m=self._allowance)
            self._feed.message(f"{s.name}: {s.error_m:.2f} m off its setpoint, past the {self._allowance:g} m tracking "
                               "allowance the plan kept room for", "yellow")
        bad = None
        if s.error_m is not None and s.error_m > o.max_deviation_m:
            bad = (Fault.OFF_TRACK, f"{s.error_m:.1f} m from its setpoint (limit {o.max_deviation_m:g} m)")
        elif s.mode != "OFFBOARD" and now - since > OFFBOARD_SETTLE_S:
            bad = (Fault.COMMAND_FAILED, f"left offboard (mode {s.mode})")
        grace = o.off_track_grace_s if bad is None or bad[0] is Fault.OFF_TRACK else MODE_GRACE_S
        if bad is None:
            self._off_since.pop(v.sysid, None)
        elif now - self._off_since.setdefault(v.sysid, now) >= grace:
            self._off_since.pop(v.sysid, None)
            s.status = Status.FAULTY
            self._report(FaultEvent(bad[0], v.sysid, bad[1]))

    def _watch_separation(self) -> None:
        """Every pair of vehicles heard from, one of them in the air: nearer than min_separation is a fault."""
        known = [v for v in self._vehicles if v.state.ned is not None and v.sysid not in self._flight.lost]
        ned = np.array([v.state.ned for v in known], float).reshape(-1, 3)
        conflicts = self._separation.check([v.sysid for v in known], ned,
                                           np.array([v.state.airborne for v in known], bool))
        by_sysid = {v.sysid: v for v in known}
        for c in conflicts:
            for sid in (c.lower, c.upper):
                by_sysid[sid].state.status = Status.FAULTY
            self._report(FaultEvent(Fault.TOO_CLOSE, c.lower, f"{c.distance_m:.2f} m apart, below min_separation "
                                    f"{self._separation.min_separation:g} m", peer=c.upper))
