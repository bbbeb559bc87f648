"""The fake fleet's own truth as view frames (`sitl fake --view`): where the simulated vehicles
really are, whatever ground station flies them.

Read from the fake fleet's thread while it flies; each value is read whole, so a frame may mix
two ticks of the simulation, never half a number.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from clipswarm_gcs.frames import ned_to_enu
from clipswarm_gcs.sitl.fake.fleet import FakeFleet
from clipswarm_gcs.view.scene import point, scene


class FakeFleetSource:
    """A live view source over a running `FakeFleet`: each vehicle's true position and state."""

    mode = "live"

    def __init__(self, fleet: FakeFleet, title: str = "sitl fake") -> None:
        self._fleet = fleet
        self._homes = {s.sysid: np.array([s.home_offset_m[1], s.home_offset_m[0], 0.0]) for s in fleet.specs}
        self._scene = scene(title, [(sid, f"fake-{sid}", home) for sid, home in self._homes.items()])
        self._start = time.monotonic()

    def scene(self) -> tuple[int, dict[str, Any]]:
        return 1, self._scene

    def frame(self) -> dict[str, Any]:
        vehicles = []
        for sid, home in self._homes.items():
            c = self._fleet.vehicle(sid).commander
            target = c.last_setpoint
            sp = None
            if target is not None and not any(math.isnan(v) for v in target.position):
                sp = point(ned_to_enu(np.asarray(target.position), home))
            vehicles.append({"sysid": sid, "p": point(ned_to_enu(np.asarray(c.body.pos), home)), "sp": sp,
                             "mode": c.mode.name, "armed": c.armed, "status": "failsafe" if c.failsafe else "sim",
                             "battery": round(100 * c.battery.remaining), "link_s": None, "err": None, "faults": []})
        return {"t": round(time.monotonic() - self._start, 2), "phase": "simulating", "progress": 0.0,
                "vehicles": vehicles, "messages": []}
