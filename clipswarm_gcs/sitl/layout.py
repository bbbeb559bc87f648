"""Where the vehicles of a generated SITL fleet talk and stand: one layout for both sides of the link.

`clipswarm-gcs sitl fake` (`fake.fleet.sitl_specs`) and generated fleet files
(`section.grid_vehicles`, `section.demo_fleet()`) both lay their vehicles out here, so a fake
fleet started by hand and a fleet file generated for the same count and spacing agree vehicle
for vehicle. It imports only `px4` (PX4's facts), so the fake PX4 may use it as well.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from clipswarm_gcs import px4

DEFAULT_GRID_SPACING = 7.5
"""Ground-grid spacing (m) of generated fleets, fake or in a fleet file: above (3 m + 2 * 1 m) *
sqrt(2), so that the collision-free straight-line transfer (CAPT) holds from the grid for the
default checked separation (Skybrush's 3 m minimum distance plus the default tracking allowance
on each side)."""

@dataclass(frozen=True)
class SitlSlot:
    """Instance `instance` of a SITL fleet: its sysid, the port it sends its API link to (where the
    ground station listens), the port it binds, and its home (m from the fleet's origin)."""

    instance: int
    sysid: int
    port: int
    bind_port: int
    north: float
    east: float


def grid_homes(count: int, spacing: float) -> list[tuple[float, float]]:
    """(north, east) of `count` homes on a near-square grid `spacing` apart, centred on the origin
    (so a show centred there flies over the middle of the fleet); row by row, eastwards."""
    cols = math.ceil(math.sqrt(count))
    rows = math.ceil(count / cols) if count else 0
    return [((i // cols - (rows - 1) / 2) * spacing, (i % cols - (cols - 1) / 2) * spacing) for i in range(count)]


def sitl_layout(count: int, spacing: float, *, port_base: int = px4.API_PORT_BASE,
                bind_base: int = px4.API_BIND_PORT_BASE, single_port: bool = False) -> list[SitlSlot]:
    """`count` vehicles numbered as PX4 SITL instances 0..count-1 (px4-rc.mavlink): instance i has
    sysid i+1 and sends to `port_base`+i, instances from 10 on sharing `port_base`+9 (14549) as
    PX4's do; with `single_port` all send to `port_base`. Vehicles that send to one port share one
    socket in the fake, so they bind one port too: `bind_base` plus that port's offset (PX4 itself
    binds 14580+i; the ground station needs none: MAVSDK answers where packets come from).
    `bind_base` 0: free ports."""
    slots = []
    for i, (north, east) in enumerate(grid_homes(count, spacing)):
        offset = 0 if single_port else px4.sitl_api_port(i) - px4.API_PORT_BASE
        slots.append(SitlSlot(i, px4.sitl_system_id(i), port_base + offset, bind_base + offset if bind_base else 0,
                              north, east))
    return slots
