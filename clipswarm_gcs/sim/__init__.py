"""A fleet of fake PX4 autopilots on MAVLink 2 / UDP loopback, for flying the GCS without SITL.

It is the other side of the radio link, so it imports nothing of clipswarm_gcs
but `clipswarm_gcs.px4` (PX4's constants) and `clipswarm_gcs.sitl_layout` (where
SITL instances talk and stand), both shared with the ground station.

Use from a program or test::

    from clipswarm_gcs.sim import FakeFleet, Faults, VehicleSpec, sitl_specs

    specs = sitl_specs(3, port_base=24540, bind_base=0,           # PX4 layout: sysid i+1 -> port_base+min(i, 9)
                       faults={2: Faults(refuse_arming=True)},
                       params={"MIS_TAKEOFF_ALT": 5.0})
    async with FakeFleet(specs, seed=1) as fleet:                  # in an asyncio program, or
        ...                                                        # `with FakeFleet(specs) as fleet:`
        fleet.endpoints        # [Endpoint(sysid, bind=(host, port), gcs=(host, port), home=GeoPoint)]
        fleet.vehicle(1).commander.mode, .armed, .body.pos ...     # inspect one vehicle

    # MAVSDK: await mavsdk.add_any_connection("udpin://127.0.0.1:24540") per distinct gcs port.

- `VehicleSpec` (pydantic, embeddable in a fleet file): sysid, gcs_port (where
  it sends; MAVSDK listens there), bind_port (0: a free one), home_offset_m
  (north, east of the fleet origin), faults (`Faults`), params (PX4
  parameters at boot, names from `px4.PARAMS`).
- `sitl_specs(count, port_base, bind_base, single_port, spacing_m, faults,
  params)` lays out PX4 SITL instances as generated fleet files do; vehicles
  sending to one port (from instance 10 on, or all with `single_port`) share
  one socket.
- `FakeFleet(specs, origin=GeoPoint, clock=Clock, seed=int, tick_hz=50)`:
  ``async with`` / `open()`/`close()` on the running loop, or ``with`` /
  `start()`/`stop()` on a background thread. `serve()` runs it in the
  foreground until Ctrl-C/SIGTERM. Fault times count from open.
- `Faults`: link_lost_at/link_back_at, packet_loss_pct, refuse_arming,
  refuse_offboard, ack_delay_s, gps_lost_at/gps_back_at, battery_pct.
- `free_udp_ports(n)`: free ports from a block of its own, so tests never clash with a
  real SITL or each other. `fleet.vehicle(sysid).set_faults(Faults(...))`
  changes faults while flying (e.g. a link loss from `fleet.now()` + 1 s).
- `FakeAutopilot` (one vehicle, MAVLink side) and `Commander` (its PX4 logic,
  MAVLink-free) can be driven by hand with explicit times for unit tests.

Modules: autopilot (MAVLink), commander (modes, arming, failsafes), dynamics
(point mass, battery), params, faults, geo (PX4's map projection), clock,
fleet (sockets and the loop).
"""

from clipswarm_gcs.sim.autopilot import FakeAutopilot
from clipswarm_gcs.sim.clock import Clock, ManualClock, MonotonicClock
from clipswarm_gcs.sim.commander import Commander
from clipswarm_gcs.sim.faults import Faults
from clipswarm_gcs.sim.fleet import SITL_ORIGIN, Endpoint, FakeFleet, VehicleSpec, free_udp_ports, serve, sitl_specs
from clipswarm_gcs.sim.geo import GeoPoint

__all__ = ["Clock", "Commander", "Endpoint", "FakeAutopilot", "FakeFleet", "Faults", "GeoPoint", "ManualClock",
           "MonotonicClock", "SITL_ORIGIN", "VehicleSpec", "free_udp_ports", "serve", "sitl_specs"]
