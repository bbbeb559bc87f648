"""What the watchdog and the landing read from telemetry, without flying: pairs too close, a settled hover, the
way down from it, a vehicle past the tracking allowance, a sysid two autopilots answer for, a low battery."""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from clipswarm_gcs.fleet.events import FlightSink
from clipswarm_gcs.fleet.flight_state import FlightState
from clipswarm_gcs.fleet.landing import (DRIFT_FLOOR_M, DRIFT_LOOKAHEAD_S, DRIFT_PAUSE_M, DRIFT_RESUME_M,
                                         DRIFT_WAIT_S, SETTLE_HOLD_S, TOUCHDOWN_GRACE_S, TOUCHDOWN_SPEED_M_S,
                                         Settling, drift_offset, hover_offset, land_when_settled)
from clipswarm_gcs.fleet.options import FlightOptions
from clipswarm_gcs.fleet.separation import SeparationMonitor
from clipswarm_gcs.fleet.vehicle import VehicleState
from clipswarm_gcs.fleet.watchdog import Watchdog

ORIGINS = {1: np.array([0.0, 0.0, 0.0]), 2: np.array([4.0, 0.0, 0.0]), 3: np.array([8.0, 0.0, 0.0])}
SYSIDS = [1, 2, 3]


def ned_at(enu: dict[int, tuple[float, float, float]]) -> np.ndarray:
    """Each vehicle's local NED for show-frame points (its NED origin is its home)."""
    return np.array([[e[1] - ORIGINS[s][1], e[0] - ORIGINS[s][0], -(e[2] - ORIGINS[s][2])] for s, e in enu.items()])


def test_a_pair_is_found_in_the_show_frame_once_lower_one_first():
    monitor = SeparationMonitor(ORIGINS, min_separation=2.0)
    air = np.ones(3, bool)
    apart = ned_at({1: (0, 0, 5), 2: (4, 0, 5), 3: (8, 0, 5)})
    assert monitor.check(SYSIDS, apart, air) == []
    # vehicle 2 drifts 2.8 m west and 0.9 m up: 1.5 m from vehicle 1 (their raw NEDs are 2.9 m apart)
    close = ned_at({1: (0, 0, 5), 2: (1.2, 0, 5.9), 3: (8, 0, 5)})
    (c,) = monitor.check(SYSIDS, close, air)
    assert (c.lower, c.upper) == (1, 2) and abs(c.distance_m - 1.5) < 1e-9
    assert monitor.check(SYSIDS, close, air) == []  # still close: not reported again
    barely = ned_at({1: (0, 0, 5), 2: (2.3, 0, 5), 3: (8, 0, 5)})  # 2.3 m: over the minimum, within its margin
    assert monitor.check(SYSIDS, barely, air) == [] and monitor.check(SYSIDS, close, air) == []  # one wander
    monitor.check(SYSIDS, apart, air)
    assert [(c.lower, c.upper) for c in monitor.check(SYSIDS, close, air)] == [(1, 2)]  # a new approach


def test_vehicles_both_on_the_ground_are_no_conflict():
    monitor = SeparationMonitor(ORIGINS, min_separation=2.0)
    near = ned_at({1: (0, 0, 0), 2: (1.0, 0, 0), 3: (8, 0, 0)})
    assert monitor.check(SYSIDS, near, np.zeros(3, bool)) == []
    (c,) = monitor.check(SYSIDS, near, np.array([False, True, False]))  # one of them takes off
    assert {c.lower, c.upper} == {1, 2}


def state(ned, vel, setpoint) -> VehicleState:
    return VehicleState(sysid=1, name="drone-1", ned=ned, vel=vel, setpoint=setpoint)


def test_settled_only_after_being_near_and_still_for_the_hold_time():
    rule = Settling(radius_m=0.3, speed_m_s=0.2, hold_s=1.0)
    hover = (0.0, 0.0, -1.2)
    far = hover_offset(state((0.5, 0.0, -1.2), (0.0, 0.0, 0.0), hover))
    near = hover_offset(state((0.1, 0.2, -1.0), (0.05, 0.0, 0.0), hover))
    moving = hover_offset(state((0.1, 0.0, -1.2), (0.0, 0.3, 0.0), hover))
    assert abs(near[0] - np.hypot(0.1, 0.2)) < 1e-12  # horizontal only
    assert not rule.update(1, far, 0.0)
    assert not rule.update(1, near, 0.5) and not rule.update(1, near, 1.4)
    assert not rule.update(1, moving, 1.5)  # moving again: the clock starts over
    assert not rule.update(1, near, 2.0) and not rule.update(1, near, 2.9)
    assert rule.update(1, near, 3.0)
    assert not rule.update(2, hover_offset(state(None, None, hover)), 10.0)  # no telemetry yet


class Heard(FlightSink):
    """What the watchdog tells the flight: events and messages, in order."""

    def __init__(self) -> None:
        self.events: list[tuple[str, int | None, dict]] = []
        self.messages: list[str] = []

    def event(self, what: str, sysid: int | None = None, **detail) -> None:
        self.events.append((what, sysid, detail))

    def message(self, text: str, style: str = "") -> None:
        self.messages.append(text)


def test_past_the_tracking_allowance_is_said_once_per_vehicle_and_is_no_fault():
    states = {sid: VehicleState(sysid=sid, name=f"drone-{sid}", landed="IN_AIR", mode="OFFBOARD", last_heard=0.0,
                                ned=(0.0, 0.0, -10.0 - 5.0 * sid), error_m=0.3) for sid in SYSIDS}
    vehicles = [SimpleNamespace(sysid=sid, state=st) for sid, st in states.items()]
    heard, faults = Heard(), []
    flight = FlightState(flying=set(SYSIDS), following_since=0.0)
    dog = Watchdog(vehicles, flight, FlightOptions(), heard, faults.append, SeparationMonitor(ORIGINS, 3.0),
                   lambda: set(SYSIDS), allowance=1.0)
    dog.check(0.1)
    assert heard.events == [] and faults == []  # 0.3 m off: within the allowance
    states[2].error_m = 1.4
    for now in (0.2, 0.3, 0.4):
        dog.check(now)
    assert heard.events == [("past_allowance", 2, {"error_m": 1.4, "allowance_m": 1.0})]
    assert len(heard.messages) == 1 and "drone-2" in heard.messages[0] and "1.40 m" in heard.messages[0]
    assert faults == []  # below max_deviation: the separation check guards the pair, no fault
    states[3].error_m = 1.2
    dog.check(0.5)
    assert [e[1] for e in heard.events] == [2, 3]


def test_a_second_autopilot_with_a_flying_sysid_is_a_fault_once_beside_a_grounded_one_an_event():
    states = {sid: VehicleState(sysid=sid, name=f"drone-{sid}", landed="IN_AIR", last_heard=0.0,
                                ned=(0.0, 0.0, -10.0 - 5.0 * sid)) for sid in SYSIDS}
    vehicles = [SimpleNamespace(sysid=sid, state=st) for sid, st in states.items()]
    heard, faults = Heard(), []
    dog = Watchdog(vehicles, FlightState(flying={v.sysid for v in vehicles[:2]}), FlightOptions(), heard,
                   faults.append, SeparationMonitor(ORIGINS, 3.0), lambda: set(SYSIDS))
    for sid in (2, 3):
        for k in range(8):  # two autopilots 10 m apart, both booted 20 s ago, taking turns at 5 Hz each
            states[sid].identity.sample(20_000 + 100 * k, 47.397742, 8.545594 + (k % 2) * 1.3e-4)
    for now in (0.1, 0.2):
        dog.check(now)
    assert [(f.fault.value, f.sysid) for f in faults] == [("duplicate_sysid", 2)]
    assert faults[0].detail.startswith("two autopilots answer as sysid 2: ")
    assert [(e[0], e[1]) for e in heard.events] == [("duplicate_sysid", 3)]


def test_a_vehicle_that_did_not_do_as_told_says_what_it_was_doing():
    s = VehicleState(sysid=3, name="drone-3", mode="TAKEOFF", armed=True, ned=(0.1, 0.0, -0.3),
                     vel=(0.0, 0.0, -0.05))
    for text in ("Takeoff detected", "Preflight Fail: ekf2 missing data", "Disarmed by auto preflight disarming",
                 "Armed by external command"):
        s.status_texts.append(text)
    doing = s.doing()
    assert doing.startswith("mode TAKEOFF, armed, 0.3 m up, climbing 0.05 m/s; it last said: ")
    assert '"Armed by external command"' in doing and '"Takeoff detected"' not in doing  # the last three
    assert VehicleState(sysid=1, name="drone-1").doing() == ("mode UNKNOWN, disarmed, no position; "
                                                             "it last said: nothing")


def test_a_flying_vehicle_of_the_show_low_on_battery_is_a_fault_once_one_dropped_before_is_not():
    states = {sid: VehicleState(sysid=sid, name=f"drone-{sid}", landed="IN_AIR", last_heard=0.0, battery_pct=60.0,
                                ned=(0.0, 0.0, -10.0 - 5.0 * sid)) for sid in SYSIDS}
    vehicles = [SimpleNamespace(sysid=sid, state=st) for sid, st in states.items()]
    heard, faults = Heard(), []
    flight = FlightState(flying=set(SYSIDS), dropped={SYSIDS[1]: "link_lost"})
    dog = Watchdog(vehicles, flight, FlightOptions(), heard, faults.append, SeparationMonitor(ORIGINS, 3.0),
                   lambda: set(SYSIDS))
    dog.check(0.1)
    assert faults == []
    for sid in SYSIDS[:2]:
        states[sid].battery_pct = 14.0
    for now in (0.2, 0.3):
        dog.check(now)
    assert [(f.fault.value, f.sysid) for f in faults] == [("low_battery", SYSIDS[0])]
    assert "battery 14 %" in faults[0].detail


class Descending:
    """Stands in for the setpoint stream's descents: what it was told, and when."""

    def __init__(self, now: list[float]) -> None:
        self.now = now
        self.descended: list[tuple[int, float, float, float]] = []
        self.paused: list[tuple[int, bool, float]] = []

    def descend(self, sysid: int, speed_m_s: float, below_m: float) -> bool:
        self.descended.append((sysid, speed_m_s, below_m, self.now[0]))
        return True

    def pause_descent(self, sysid: int, paused: bool) -> None:
        self.paused.append((sysid, paused, self.now[0]))


def test_a_descent_pauses_while_the_vehicle_is_pushed_off_its_point_and_lands_later_for_it():
    now = [0.0]
    v = SimpleNamespace(sysid=1, state=state((0.05, 0.0, -1.2), (0.0, 0.0, 0.0), (0.0, 0.0, -1.2)))
    v.state.landed = "IN_AIR"
    descents, landed = Descending(now), []
    path = {1.0: (DRIFT_PAUSE_M + 0.1, -1.0), 2.0: (DRIFT_RESUME_M + 0.05, -1.0), 3.0: (DRIFT_RESUME_M - 0.05, -1.0),
            4.0: (DRIFT_PAUSE_M + 0.1, -DRIFT_FLOOR_M / 2)}  # pushed off, coming back, back, off again near the ground

    async def land(ready: list[int]) -> None:
        landed.extend((sid, now[0]) for sid in ready)
        now[0] = round(now[0] + 0.25, 2)
        if now[0] in path:
            off, height = path[now[0]]
            v.state.ned = (off, 0.0, height)

    asyncio.run(land_when_settled([v], lambda: now[0], Heard(), land, timeout_s=30.0, descents=descents))
    [(_, _, _, began)] = descents.descended
    assert [(p, t) for _, p, t in descents.paused] == [(True, 1.0), (False, 3.0)]  # near the ground it sinks on
    # never reported on the ground: handed over once overdue, the two seconds it waited later
    due = began + 1.2 / TOUCHDOWN_SPEED_M_S + TOUCHDOWN_GRACE_S + 2.0
    [(sid, at)] = landed
    assert sid == 1 and due <= at < due + 0.25  # the first step of the wait at or after it


def test_a_descent_pauses_on_where_its_vehicle_is_heading_not_only_where_it_is():
    now = [0.0]
    v = SimpleNamespace(sysid=1, state=state((0.05, 0.0, -1.2), (0.0, 0.0, 0.0), (0.0, 0.0, -1.2)))
    v.state.landed = "IN_AIR"
    descents = Descending(now)
    near = DRIFT_RESUME_M - 0.05  # within reach of sinking on by where it is, but moving off fast
    heading_off = (DRIFT_PAUSE_M - near + 0.1) / DRIFT_LOOKAHEAD_S

    async def land(ready: list[int]) -> None:
        now[0] = round(now[0] + 0.25, 2)
        if now[0] == 1.0:
            v.state.ned, v.state.vel = (near, 0.0, -1.0), (heading_off, 0.0, 0.3)
        elif now[0] == 2.0:  # still as near, now coming back
            v.state.vel = (-heading_off, 0.0, 0.0)

    asyncio.run(land_when_settled([v], lambda: now[0], Heard(), land, timeout_s=30.0, descents=descents))
    assert drift_offset(v.state) < DRIFT_RESUME_M < near + heading_off * DRIFT_LOOKAHEAD_S
    assert [(p, t) for _, p, t in descents.paused] == [(True, 1.0), (False, 2.0)]


class CannotDescend(Descending):
    """Descents that decline every vehicle, as the stream declines one it never sent a setpoint."""

    def descend(self, sysid: int, speed_m_s: float, below_m: float) -> bool:
        super().descend(sysid, speed_m_s, below_m)
        return False


def test_a_vehicle_that_cannot_be_flown_down_goes_to_land_at_once_and_is_never_paused():
    now = [0.0]
    v = SimpleNamespace(sysid=1, state=state((0.05, 0.0, -1.2), (0.0, 0.0, 0.0), (0.0, 0.0, -1.2)))
    v.state.landed = "IN_AIR"
    descents, landed = CannotDescend(now), []

    async def land(ready: list[int]) -> None:
        landed.extend((sid, now[0]) for sid in ready)
        now[0] = round(now[0] + 0.25, 2)
        v.state.ned = (DRIFT_PAUSE_M + 0.2, 0.0, -1.2)  # pushed off once settled: no descent of its own to pause

    asyncio.run(land_when_settled([v], lambda: now[0], Heard(), land, timeout_s=30.0, descents=descents))
    [(_, _, _, asked)] = descents.descended
    assert landed == [(1, asked)] and descents.paused == []
    assert v.state.status.name != "LANDING"  # whoever sends PX4's Land says so


def test_each_settled_vehicle_is_flown_down_and_handed_to_land_once_on_the_ground():
    now = [0.0]
    hover = (0.0, 0.0, -1.2)
    a, b = (SimpleNamespace(sysid=s, state=state((0.05, 0.0, -1.2), (0.0, 0.0, 0.0), hover)) for s in (1, 2))
    b.state.ned = (0.8, 0.0, -1.2)  # far off its hover point: waits for the timeout
    for v in (a, b):
        v.state.landed = "IN_AIR"
    landed: list[tuple[int, float]] = []
    descents = Descending(now)

    async def land(ready: list[int]) -> None:
        landed.extend((sid, now[0]) for sid in ready)
        now[0] += 0.25  # each step of the wait: a quarter of a second of flight
        if now[0] >= 3.0:
            a.state.landed = "ON_GROUND"  # it got down at 3 s; b never reports it

    heard = Heard()
    asyncio.run(land_when_settled([a, b], lambda: now[0], heard, land, timeout_s=5.0, descents=descents))
    (sid_a, speed, below, at_a), (sid_b, _, _, at_b) = descents.descended
    # b, off its point at the timeout, starts down and waits on the way for as long as a descent may
    (pause, paused_at), (sink_on, sinks_at) = [(p, t) for _, p, t in descents.paused]
    assert {sid for sid, _, _ in descents.paused} == {2} and (pause, sink_on) == (True, False)
    assert paused_at == pytest.approx(at_b, abs=0.3) and sinks_at == pytest.approx(5.0 + DRIFT_WAIT_S, abs=0.3)
    assert (sid_a, sid_b) == (1, 2) and speed == TOUCHDOWN_SPEED_M_S and below > 0
    assert at_a == pytest.approx(SETTLE_HOLD_S, abs=0.3) and at_b > 5.0
    # a lands once on the ground; b, which never says so, once its descent from 1.2 m is overdue
    assert landed[0] == (1, 3.0)
    assert landed[1][0] == 2 and landed[1][1] >= sinks_at + 1.2 / TOUCHDOWN_SPEED_M_S + TOUCHDOWN_GRACE_S
    settled = {sid: d["settled"] for what, sid, d in heard.events if what == "settled"}
    assert settled == {1: True, 2: False}


def test_the_landing_tuner_lands_its_simulated_hovers_with_the_fleets_own_rule():
    """scripts/tune_landing.py drives `land_when_settled` itself on a simulated clock: its paused descents
    are the rule's (a push off the point stops the sinking), not a copy of it."""
    sys.path.insert(0, str(Path(__file__).parents[1] / "scripts"))
    import tune_landing

    runs = {straight: [tune_landing.touchdown(seed, straight) for seed in range(6)] for straight in (True, False)}
    for straight, landed in runs.items():
        assert all(0.0 <= d < 1.0 and 1.5 < s < 30.0 for d, s in landed), (straight, landed)
    assert sum(s for _, s in runs[False]) > sum(s for _, s in runs[True])  # a paused descent takes longer
    assert runs[False] != runs[True]
