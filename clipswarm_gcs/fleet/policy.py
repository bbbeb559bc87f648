"""What the fleet does when something goes wrong: a pure decision, carried out by the manager.

A fault (Ctrl-C, a lost link, a vehicle off its trajectory, two vehicles too close,
a refused command, a failed preflight) goes in; per-vehicle actions come out, in two
steps: `now`, and `then` once the faulty vehicles are down (or out of reach) or the
hold time is up. Under `reform`, `then` is REFORM for the vehicles still in the show:
the manager re-plans the show for them and flies on at once (or lands them, as the
`stop` policy does, if that plan cannot be made or checked).
Keeping the decision apart from MAVSDK makes every policy testable without flying.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum


class Policy(str, Enum):
    """The fleet policy named on the command line (`--policy`)."""

    STOP = "stop"  # the faulty vehicle lands, the others hold, then land: the show stops
    HOLD_ALL = "hold-all"  # everyone holds for the hold time, then lands
    LAND_ALL = "land-all"  # everyone lands where it is
    RETURN_ALL = "return-all"  # everyone returns to its launch point and lands
    REFORM = "reform"  # (the default) the faulty vehicle lands, the others re-form the show without it, fly on


class Fault(str, Enum):
    INTERRUPT = "interrupt"  # Ctrl-C / SIGTERM
    LINK_LOST = "link_lost"  # no heartbeat / telemetry for the link timeout
    OFF_TRACK = "off_track"  # farther than the allowed distance from its setpoint
    TOO_CLOSE = "too_close"  # two vehicles nearer each other than min_separation (telemetry)
    PREFLIGHT = "preflight_failed"
    ARM_REFUSED = "arm_refused"
    TAKEOFF_FAILED = "takeoff_failed"
    OFFBOARD_REFUSED = "offboard_refused"
    COMMAND_FAILED = "command_failed"  # any other command a vehicle refused or did not ack
    DUPLICATE_SYSID = "duplicate_sysid"  # two autopilots answer as one sysid (`identity.py`)
    LOW_BATTERY = "low_battery"  # a flying vehicle's battery below PX4's low threshold (BAT_LOW_THR)
    TASK_FAILED = "task_failed"  # a flight task of the ground station stopped (watchdog, lights, setpoints)
    SINK_FAILED = "sink_failed"  # the mission record could not be written
    REFORM_FAILED = "reform_failed"  # too few vehicles left for the show, or its re-plan failed its check


DROP_OUTS = frozenset({Fault.LINK_LOST, Fault.OFF_TRACK, Fault.TOO_CLOSE, Fault.PREFLIGHT, Fault.ARM_REFUSED,
                       Fault.TAKEOFF_FAILED, Fault.OFFBOARD_REFUSED, Fault.COMMAND_FAILED, Fault.DUPLICATE_SYSID,
                       Fault.LOW_BATTERY})
"""Faults of one vehicle (or a pair) that the show can go on without: under `reform` they drop out.
Every other fault (Ctrl-C, a failed task or record, a failed re-plan) is the whole fleet's."""


class Action(str, Enum):
    HOLD = "hold"  # stay where it is (the manager keeps it on its current setpoint)
    LAND = "land"
    RETURN = "return"  # PX4 return mode: back to its launch point, land
    DISARM = "disarm"  # on the ground, armed: stop the motors
    REFORM = "reform"  # fly on in the show re-planned without the faulty ones
    NONE = "none"  # nothing to do, or nothing can be sent (its link is gone)


@dataclass(frozen=True)
class FaultEvent:
    fault: Fault
    sysid: int | None  # None: the whole fleet (Ctrl-C, a fleet-wide preflight failure)
    detail: str = ""
    peer: int | None = None  # the other vehicle of a pair (TOO_CLOSE: sysid is the lower one)

    @property
    def vehicles(self) -> set[int]:
        """The faulty vehicles: none, one, or a pair."""
        return {s for s in (self.sysid, self.peer) if s is not None}

    def describe(self) -> str:
        who = (f"vehicles {self.sysid} and {self.peer}" if self.peer is not None
               else f"vehicle {self.sysid}" if self.sysid is not None else "fleet")
        return f"{self.fault.value} ({who})" + (f": {self.detail}" if self.detail else "")


def drops_out(policy: Policy, event: FaultEvent, show: set[int]) -> bool:
    """Whether `policy` answers `event` by dropping its vehicles from a show that goes on without them."""
    return policy is Policy.REFORM and event.fault in DROP_OUTS and bool(event.vehicles) and event.vehicles <= show


@dataclass
class Response:
    """Per-vehicle actions: `now` at once, `then` after the faulty ones are down or the hold is over."""

    now: dict[int, Action]
    then: dict[int, Action] = field(default_factory=dict)
    reason: str = ""

    def summary(self) -> str:
        def fmt(actions: dict[int, Action]) -> str:
            groups: dict[Action, list[int]] = {}
            for sysid, act in sorted(actions.items()):
                groups.setdefault(act, []).append(sysid)
            return ", ".join(f"{act.value} {ids}" for act, ids in groups.items()) or "nothing"

        text = f"now: {fmt(self.now)}"
        if self.then:
            text += f"; then: {fmt(self.then)}"
        return text


def respond(
    policy: Policy,
    event: FaultEvent,
    *,
    vehicles: set[int],
    airborne: set[int],
    armed: set[int],
    reachable: set[int],
    show: set[int] | None = None,
) -> Response:
    """Decide what every vehicle of the fleet does after `event`.

    Vehicles on the ground never take off because of a fault: armed ones are
    disarmed, the rest left alone. Vehicles out of reach get NONE (PX4's own
    failsafe decides for them). Airborne vehicles follow the policy, except the
    two of a TOO_CLOSE pair: whatever the policy, both hold where they are, then
    land (the manager lands the lower one first: a landing waits while another
    vehicle is below it). Landing or returning at once could take one through
    the other: the upper one would come down on the lower one, and PX4's return
    climbs first.

    `reform` answers a drop-out (`DROP_OUTS`, of vehicles in the `show`) with LAND for the
    faulty ones, a pair too (the manager lands the lower one first), DISARM for a faulty one
    armed on the ground, and REFORM for the rest of the show, in the air or on the ground;
    vehicles out of the show (dropped before, still landing) are left to it. Any other fault
    gets the `stop` policy's answer.
    """
    faulty = event.vehicles
    show = set(vehicles) if show is None else show
    if drops_out(policy, event, show):
        return _drop_out(faulty, vehicles=vehicles, airborne=airborne, armed=armed, reachable=reachable,
                         show=show, reason=event.describe())
    if policy is Policy.REFORM:
        policy = Policy.STOP
    pair = faulty if event.fault is Fault.TOO_CLOSE else set()
    now: dict[int, Action] = {}
    then: dict[int, Action] = {}
    for sysid in sorted(vehicles):
        if sysid not in reachable:
            now[sysid] = Action.NONE
        elif sysid not in airborne:
            now[sysid] = Action.DISARM if sysid in armed else Action.NONE
        elif sysid not in show:
            now[sysid] = Action.NONE  # dropped out before, landing on its own
        elif sysid in pair:
            now[sysid], then[sysid] = Action.HOLD, Action.LAND
        elif policy is Policy.LAND_ALL:
            now[sysid] = Action.LAND
        elif policy is Policy.RETURN_ALL:
            now[sysid] = Action.RETURN
        elif policy is Policy.HOLD_ALL:
            now[sysid], then[sysid] = Action.HOLD, Action.LAND
        elif sysid in faulty:
            now[sysid] = Action.LAND
        else:
            now[sysid], then[sysid] = Action.HOLD, Action.LAND
    return Response(now=now, then=then, reason=event.describe())


def _drop_out(faulty: set[int], *, vehicles: set[int], airborne: set[int], armed: set[int], reachable: set[int],
              show: set[int], reason: str) -> Response:
    """`reform`'s answer to a drop-out: the faulty ones come down, the rest of the show re-forms."""
    now: dict[int, Action] = {}
    then: dict[int, Action] = {}
    for sysid in sorted(vehicles):
        if sysid not in reachable:
            now[sysid] = Action.NONE
        elif sysid in faulty:
            now[sysid] = Action.LAND if sysid in airborne else Action.DISARM if sysid in armed else Action.NONE
        elif sysid in show:
            now[sysid], then[sysid] = Action.NONE, Action.REFORM
        else:
            now[sysid] = Action.NONE
    return Response(now=now, then=then, reason=reason)
