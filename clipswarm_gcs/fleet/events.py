"""The flight-events feed: what the fleet tells the world while it flies.

The fleet manager, its vehicles and the setpoint stream emit to one `FlightFeed`,
which fans every call out to its sinks: the mission record, the terminal table, a
live web view. So `fleet/` knows no sink by name, and a new one plugs in without
touching the flight code. Sinks must return at once (buffer, never block): the
stream's 20 Hz tick waits on them. A sink that raises is dropped and the others are told
(`sink_failed`): the table or a live view is best effort, and the flight goes on without
it; the record is `critical`, and its failure is also a fault the fleet policy answers.
Most calls come on the event loop's thread; the
position samples (`sample` "ned" and "gps") and `event("mavsdk_log")` come on MAVSDK's
callback threads, where the fleet takes them so as not to wake the loop per message.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import Any

GROUND_PHASES = ("connecting", "preflight", "planning")
"""Phases before anything is armed. The record has lines of their own for them (connections,
preflight, the plan), so its phase events are those of the flight, from arming on."""


class FlightSink:
    """One consumer of the feed; every method is optional (the default ignores the call)."""

    critical = False
    """A sink the flight cannot go on without (the record): its failure is a fault, not only a message."""

    def event(self, what: str, sysid: int | None = None, **detail: Any) -> None:
        """Something happened (connected, fault, policy decision, command ...)."""

    def sample(self, name: str, sysid: int, *values: Any, t: float) -> None:
        """One telemetry sample of a vehicle (`name` as the record's sample rows), at mission time t."""

    def setpoints(self, t: Sequence[float], sysids: Sequence[int], plan_t: Sequence[float],
                  ned: Sequence[Sequence[float]], vel: Sequence[Sequence[float]],
                  acc: Sequence[Sequence[float]]) -> None:
        """One stream tick: the setpoint sent to each vehicle (local NED), at the plan's time plan_t."""

    def phase(self, name: str, progress: float) -> None:
        """The flight's phase and how far through the whole plan it is (0..1); sent on every change
        of phase and, while the plan is followed, a few times a second as progress advances."""

    def message(self, text: str, style: str = "") -> None:
        """A line for people (a decision, a warning), with a rich style."""

    def plan(self, plan: dict[str, Any]) -> None:
        """The plan about to be flown (`Plan.to_dict()`), once made from where the vehicles stand."""

    def replan(self, plan: dict[str, Any]) -> None:
        """A plan that replaces the one flown from now on: the show re-formed for the vehicles left (a
        `reformed` event says who dropped, from which plan time, and how long planning took)."""


SinkFailure = Callable[[FlightSink, Exception], None]


class FlightFeed(FlightSink):
    """The mission clock and the sinks it fans out to, in the order they were given.

    `on_critical` hears of a critical sink that failed (the fleet manager makes it a fault)."""

    def __init__(self, clock: Callable[[], float], sinks: Sequence[FlightSink] = (),
                 on_critical: SinkFailure | None = None) -> None:
        self.now = clock
        self.on_critical = on_critical
        self._sinks: tuple[FlightSink, ...] = tuple(sinks)  # replaced, never changed: MAVSDK's threads read it
        self._lock = threading.Lock()
        self.failed: list[str] = []

    @property
    def sinks(self) -> tuple[FlightSink, ...]:
        return self._sinks

    def add(self, sink: FlightSink) -> None:
        with self._lock:
            self._sinks = (*self._sinks, sink)

    def _failed(self, sink: FlightSink, err: Exception) -> None:
        """Drop a sink that raised, once, and tell the others which one and why."""
        with self._lock:
            if sink not in self._sinks:
                return  # another thread dropped it already
            self._sinks = tuple(s for s in self._sinks if s is not sink)
        name = type(sink).__name__
        self.failed.append(name)
        self.event("sink_failed", sink=name, critical=sink.critical, error=f"{type(err).__name__}: {err}")
        self.message(f"{name} failed and was dropped ({type(err).__name__}: {err})"
                     + ("; the flight cannot go on without it" if sink.critical else "; the flight goes on"),
                     "bold red" if sink.critical else "yellow")
        if sink.critical and self.on_critical is not None:
            self.on_critical(sink, err)

    def _each(self, method: str, *args: Any, **kwargs: Any) -> None:
        """Call `method` on every sink; one that raises is dropped (`_failed`), the rest still get the call."""
        for sink in self._sinks:
            try:
                getattr(sink, method)(*args, **kwargs)
            except Exception as err:  # noqa: BLE001 - whatever a sink's bug, the flight goes on
                self._failed(sink, err)

    def event(self, what: str, sysid: int | None = None, **detail: Any) -> None:
        self._each("event", what, sysid, **detail)

    def sample(self, name: str, sysid: int, *values: Any, t: float) -> None:
        self._each("sample", name, sysid, *values, t=t)

    def setpoints(self, t: Sequence[float], sysids: Sequence[int], plan_t: Sequence[float],
                  ned: Sequence[Sequence[float]], vel: Sequence[Sequence[float]],
                  acc: Sequence[Sequence[float]]) -> None:
        self._each("setpoints", t, sysids, plan_t, ned, vel, acc)

    def phase(self, name: str, progress: float) -> None:
        self._each("phase", name, progress)

    def message(self, text: str, style: str = "") -> None:
        self._each("message", text, style)

    def plan(self, plan: dict[str, Any]) -> None:
        self._each("plan", plan)

    def replan(self, plan: dict[str, Any]) -> None:
        self._each("replan", plan)
