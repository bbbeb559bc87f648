"""A flight in progress as frames for the view: a flight-events sink plus the vehicles' states.

The sink calls (phase, messages) only store what they are given, and `frame()` reads the
vehicles' latest state when the server asks for it, on the server's thread: the flight
never waits for the page, however slow the page is.
"""

from __future__ import annotations

import contextlib
import math
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np

from clipswarm_gcs.colour import NEUTRAL
from clipswarm_gcs.fleet.events import FlightSink
from clipswarm_gcs.fleet.manager import FleetManager
from clipswarm_gcs.fleet.vehicle import VehicleState
from clipswarm_gcs.planning.types import Plan
from clipswarm_gcs.view.scene import MESSAGES_KEPT, plan_scene, vehicle_frame
from clipswarm_gcs.view.server import ViewServer


class LiveView(FlightSink):
    """The live source of the view server: `scene()` and `frame()` on demand, fed by the flight."""

    mode = "live"

    def __init__(self, scene: dict[str, Any]) -> None:
        self._clock: Callable[[], float] = lambda: 0.0
        self._scene = scene
        self._version = 1
        self._origins = {v["sysid"]: np.asarray(v["home"], float) for v in scene["vehicles"]}
        self._states: Callable[[], Sequence[VehicleState]] = tuple
        self._phase, self._progress = "connecting", 0.0
        self._plan: Plan | None = None
        self._plan_t = math.nan  # the plan time the last setpoints followed (NaN: none did)
        self._messages: deque[tuple[float, str, str]] = deque(maxlen=MESSAGES_KEPT)

    def watch(self, fleet: FleetManager) -> None:
        """Read the vehicles' latest state and the mission clock from the fleet manager about to fly."""
        self._states, self._clock = fleet.states, fleet.clock

    def plan(self, plan: dict[str, Any]) -> None:
        """The plan is made: draw its formations, and place each vehicle from its real NED origin."""
        made = self._plan = Plan.from_dict(plan)
        self._origins = {s: np.asarray(h, float) for s, h in zip(made.sysids, made.homes)}
        self._scene = plan_scene(made, self._scene["title"])
        self._version += 1

    def replan(self, plan: dict[str, Any]) -> None:
        """The show re-formed: draw its formations for the vehicles left; those that dropped out stay in
        view (at their own origins) as they come down."""
        made = self._plan = Plan.from_dict(plan)
        self._scene = {**self._scene, "formations": plan_scene(made, self._scene["title"])["formations"]}
        self._version += 1

    def scene(self) -> tuple[int, dict[str, Any]]:
        return self._version, self._scene

    def frame(self) -> dict[str, Any]:
        now = self._clock()
        origins = self._origins
        vehicles = [vehicle_frame(s, origins[s.sysid], now) for s in list(self._states()) if s.sysid in origins]
        plan, plan_t = self._plan, self._plan_t
        light = plan.light_at(plan_t) if plan is not None and math.isfinite(plan_t) else NEUTRAL
        return {"t": round(now, 2), "phase": self._phase, "progress": round(self._progress, 4), "light": light.hex,
                "vehicles": vehicles, "messages": [[round(t, 2), text, style] for t, text, style in self._messages]}

    def setpoints(self, t: Sequence[float], sysids: Sequence[int], plan_t: Sequence[float],
                  ned: Sequence[Sequence[float]], vel: Sequence[Sequence[float]],
                  acc: Sequence[Sequence[float]]) -> None:
        followed = [p for p in plan_t if math.isfinite(p)]
        self._plan_t = max(followed) if followed else math.nan

    def phase(self, name: str, progress: float) -> None:
        self._phase, self._progress = name, max(0.0, min(1.0, progress))

    def message(self, text: str, style: str = "") -> None:
        self._messages.append((self._clock(), text, style))


@contextlib.contextmanager
def serve_live(scene: dict[str, Any], host: str, port: int, console: Any) -> Iterator[LiveView]:
    """A live view of the flight to come, served for the duration of the block."""
    view = LiveView(scene)
    with ViewServer(view, host, port) as server:
        console.print(f"view: {server.url} (live; open it in a browser)")
        yield view
