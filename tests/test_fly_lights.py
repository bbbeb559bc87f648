"""`Lights`: each vehicle is sent its light only when it changes, one command at a time, and a
refused light is told, never raised (stand-in vehicles: no MAVLink)."""

from __future__ import annotations

import asyncio

import pytest

from clipswarm_gcs.colour import NEUTRAL, Colour
from clipswarm_gcs.fleet.lights import Lights, light_command
from clipswarm_gcs.fleet.vehicle import CommandFailed, VehicleState

RED, GREEN, BLUE = Colour("red", (255, 0, 0)), Colour("green", (0, 255, 0)), Colour("blue", (0, 0, 255))


class Feed:
    def __init__(self) -> None:
        self.events: list[tuple[str, int | None, dict]] = []

    def event(self, what: str, sysid: int | None = None, **detail) -> None:
        self.events.append((what, sysid, detail))


class Vehicle:
    """Answers each command at once, or, if `held`, only when the test lets it (`answer`); refuses the
    lights of the colours in `refuse`. No wall clock: what was out when is the test's to say."""

    def __init__(self, sysid: int, held: bool = False, refuse: tuple[Colour, ...] = ()) -> None:
        self.sysid, self.refuse = sysid, refuse
        self.state = VehicleState(sysid, f"drone-{sysid}")
        self.sent: list[Colour] = []
        self._gate = asyncio.Event()
        if not held:
            self._gate.set()

    async def command_long(self, name: str, fields: dict) -> None:
        assert name == "light" and fields["command"] == 187 and fields["param7"] == 0.0
        colour = next(c for c in (NEUTRAL, RED, GREEN, BLUE) if light_command(c) == fields)
        self.sent.append(colour)
        await self._gate.wait()
        if colour in self.refuse:
            raise CommandFailed(self.sysid, "light", "DENIED")

    def answer(self) -> None:
        """From now on every command is answered at once (the one out, and the next)."""
        self._gate.set()


async def settled() -> None:
    """Let every task that can run, run: the lights' task and the sends it starts take a few loop turns."""
    for _ in range(20):
        await asyncio.sleep(0)


def run_with(lights: Lights, steps) -> None:
    """Each step, then the loop settled, with the lights' task running throughout."""
    async def scenario() -> None:
        task = asyncio.create_task(lights.run())
        for step in steps:
            step()
            await settled()
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)

    asyncio.run(scenario())


@pytest.mark.timeout(10)
def test_a_light_goes_once_per_change_and_is_told_when_acknowledged():
    vs, feed = [Vehicle(1), Vehicle(2)], Feed()
    lights = Lights(vs, feed)
    run_with(lights, [lambda: lights.want([1, 2], NEUTRAL), lambda: lights.want([1, 2], NEUTRAL),
                      lambda: lights.want([1, 2], RED), lambda: lights.want([1], RED)])
    assert [v.sent for v in vs] == [[NEUTRAL, RED], [NEUTRAL, RED]]
    assert [(what, sid, d["name"]) for what, sid, d in feed.events if sid == 1] == [("light", 1, "dim white"),
                                                                                   ("light", 1, "red")]
    assert ("light", 2, {"name": "red", "rgb": [255, 0, 0]}) in feed.events
    assert vs[0].state.light == RED
    assert light_command(RED)["param1"] == 1.0 and light_command(RED)["param2"] == -1.0


@pytest.mark.timeout(10)
def test_changes_while_a_light_is_out_leave_only_the_latest_to_send():
    slow, feed = Vehicle(1, held=True), Feed()
    lights = Lights([slow], feed)
    run_with(lights, [lambda: lights.want([1], RED), lambda: lights.want([1], GREEN),
                      lambda: lights.want([1], BLUE), lambda: None, slow.answer, lambda: None])
    assert slow.sent == [RED, BLUE]  # green was wanted only while red was out
    assert [(what, d["name"]) for what, _, d in feed.events] == [("light", "red"), ("light", "blue")]


@pytest.mark.timeout(10)
def test_a_refused_light_is_told_and_the_next_change_still_goes():
    v, feed = Vehicle(1, refuse=(RED,)), Feed()
    lights = Lights([v], feed)
    run_with(lights, [lambda: lights.want([1], RED), lambda: lights.want([1], GREEN)])
    assert v.sent == [RED, GREEN]
    assert [what for what, _, _ in feed.events] == ["light_failed", "light"] and v.state.light == GREEN
