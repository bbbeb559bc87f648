"""A command that goes unanswered is resent only to a vehicle still heard from."""

from __future__ import annotations

import asyncio
from types import SimpleNamespace

import pytest

from clipswarm_gcs.fleet.vehicle import RESEND_UNANSWERED, CommandFailed, Vehicle, VehicleState


def _vehicle(heard_while_waiting: bool) -> tuple[SimpleNamespace, list[float]]:
    """The parts of a Vehicle that `_command` uses: its state, its clock and one unanswered attempt a second."""
    clock = SimpleNamespace(now=0.0)
    sent: list[float] = []
    v = SimpleNamespace(state=VehicleState(sysid=3, name="drone-3"), _clock=lambda: clock.now)

    async def unanswered(name, call, timeout_s):
        sent.append(clock.now)
        clock.now += 1.0
        if heard_while_waiting:
            v.state.last_heard = clock.now - 0.5  # telemetry kept coming: the link lost only the command
        raise CommandFailed(3, name, "TIMEOUT", unanswered=True)

    v._command_once = unanswered
    return v, sent


@pytest.mark.parametrize("heard, attempts", [(True, RESEND_UNANSWERED + 1), (False, 1)])
def test_an_unanswered_command_is_resent_only_while_the_vehicle_is_heard(heard, attempts):
    v, sent = _vehicle(heard)
    with pytest.raises(CommandFailed, match="TIMEOUT"):
        asyncio.run(Vehicle._command(v, "offboard_start", lambda: None))
    assert len(sent) == attempts
