"""The fleet policy as a decision: who holds, who lands, who is left to its own failsafe."""

from __future__ import annotations

import pytest

from clipswarm_gcs.fleet.policy import Action, Fault, FaultEvent, Policy, drops_out, respond

ALL = {1, 2, 3, 4}


def decide(policy, event, airborne=ALL, armed=ALL, reachable=ALL, show=ALL):
    return respond(policy, event, vehicles=ALL, airborne=set(airborne), armed=set(armed), reachable=set(reachable),
                   show=set(show))


def test_default_faulty_lands_others_hold_then_land():
    r = decide(Policy.STOP, FaultEvent(Fault.OFF_TRACK, 2, "3.4 m"))
    assert r.now == {1: Action.HOLD, 2: Action.LAND, 3: Action.HOLD, 4: Action.HOLD}
    assert r.then == {1: Action.LAND, 3: Action.LAND, 4: Action.LAND}
    assert "off_track (vehicle 2): 3.4 m" == r.reason
    assert r.summary() == "now: hold [1, 3, 4], land [2]; then: land [1, 3, 4]"


def test_lost_vehicle_gets_nothing_it_cannot_receive():
    r = decide(Policy.STOP, FaultEvent(Fault.LINK_LOST, 3), reachable=ALL - {3})
    assert r.now[3] is Action.NONE and 3 not in r.then
    assert r.now[1] is Action.HOLD and r.then[1] is Action.LAND


def test_interrupt_has_no_faulty_vehicle_everyone_holds_then_lands():
    r = decide(Policy.STOP, FaultEvent(Fault.INTERRUPT, None, "SIGINT"))
    assert set(r.now.values()) == {Action.HOLD} and set(r.then.values()) == {Action.LAND}


@pytest.mark.parametrize("policy, now, then", [
    (Policy.HOLD_ALL, Action.HOLD, Action.LAND),
    (Policy.LAND_ALL, Action.LAND, None),
    (Policy.RETURN_ALL, Action.RETURN, None),
])
def test_fleet_wide_policies_treat_the_faulty_one_like_the_rest(policy, now, then):
    r = decide(policy, FaultEvent(Fault.OFF_TRACK, 2))
    assert set(r.now.values()) == {now}
    assert r.then == ({s: then for s in ALL} if then else {})


def test_on_the_ground_nothing_takes_off_armed_ones_disarm():
    r = decide(Policy.STOP, FaultEvent(Fault.ARM_REFUSED, 4), airborne=set(), armed={1, 2})
    assert r.now == {1: Action.DISARM, 2: Action.DISARM, 3: Action.NONE, 4: Action.NONE}
    assert r.then == {}


def test_preflight_failure_before_arming_does_nothing():
    r = decide(Policy.LAND_ALL, FaultEvent(Fault.PREFLIGHT, None, "drone-2: battery 10%"), airborne=set(),
               armed=set())
    assert set(r.now.values()) == {Action.NONE} and r.then == {}


def test_vehicles_still_on_the_ground_stay_there_while_others_fly():
    r = decide(Policy.STOP, FaultEvent(Fault.TAKEOFF_FAILED, 1), airborne={2, 3}, armed={1, 2, 3})
    assert r.now == {1: Action.DISARM, 2: Action.HOLD, 3: Action.HOLD, 4: Action.NONE}
    assert r.then == {2: Action.LAND, 3: Action.LAND}


@pytest.mark.parametrize("policy", [p for p in Policy if p is not Policy.REFORM])
def test_a_pair_too_close_holds_then_lands_whatever_the_policy(policy):
    r = decide(policy, FaultEvent(Fault.TOO_CLOSE, 2, "1.4 m apart", peer=3))
    assert r.now[2] is Action.HOLD and r.now[3] is Action.HOLD
    assert r.then[2] is Action.LAND and r.then[3] is Action.LAND
    assert r.reason == "too_close (vehicles 2 and 3): 1.4 m apart"
    others = {r.now[1], r.now[4]}
    assert others == {decide(policy, FaultEvent(Fault.INTERRUPT, None)).now[1]}  # as for a fleet-wide fault


def test_reform_lands_the_faulty_one_and_the_rest_re_form():
    r = decide(Policy.REFORM, FaultEvent(Fault.LINK_LOST, 2, "silent for 1.6 s"), reachable=ALL)
    assert r.now == {1: Action.NONE, 2: Action.LAND, 3: Action.NONE, 4: Action.NONE}
    assert r.then == {1: Action.REFORM, 3: Action.REFORM, 4: Action.REFORM}


def test_reform_drops_a_pair_too_close_and_leaves_those_dropped_before_alone():
    r = decide(Policy.REFORM, FaultEvent(Fault.TOO_CLOSE, 2, "1.4 m apart", peer=3), show={1, 2, 3})
    assert r.now == {1: Action.NONE, 2: Action.LAND, 3: Action.LAND, 4: Action.NONE}
    assert r.then == {1: Action.REFORM}


def test_reform_before_take_off_disarms_the_refused_one_and_keeps_the_rest_armed():
    r = decide(Policy.REFORM, FaultEvent(Fault.ARM_REFUSED, 4), airborne=set(), armed={1, 2, 3})
    assert r.now == {1: Action.NONE, 2: Action.NONE, 3: Action.NONE, 4: Action.NONE}
    assert r.then == {1: Action.REFORM, 2: Action.REFORM, 3: Action.REFORM}


@pytest.mark.parametrize("event", [FaultEvent(Fault.INTERRUPT, None, "SIGINT"),
                                   FaultEvent(Fault.TASK_FAILED, None, "the watchdog task failed"),
                                   FaultEvent(Fault.REFORM_FAILED, None, "2 vehicles left, the show needs 3")])
def test_reform_answers_a_fleet_fault_as_the_default_and_leaves_the_dropped_landing(event):
    r = decide(Policy.REFORM, event, show={1, 2, 3})
    assert r.now == {1: Action.HOLD, 2: Action.HOLD, 3: Action.HOLD, 4: Action.NONE}
    assert r.then == {1: Action.LAND, 2: Action.LAND, 3: Action.LAND}
    assert not drops_out(Policy.REFORM, event, {1, 2, 3})
