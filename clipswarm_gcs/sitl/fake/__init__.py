"""A fleet of fake PX4 autopilots on MAVLink 2 / UDP loopback, for flying the GCS without SITL.

It is the other side of the radio link, so it imports nothing of clipswarm_gcs but what both
sides share: `clipswarm_gcs.px4` (PX4's constants), `clipswarm_gcs.frames` (PX4's earth model)
and `clipswarm_gcs.sitl.layout` (where SITL instances talk and stand).

Use from a program or test::

    from clipswarm_gcs.sitl.fake.faults import Faults
    from clipswarm_gcs.sitl.fake.fleet import FakeFleet, sitl_specs

    specs = sitl_specs(3, port_base=24540, bind_base=0,           # PX4 layout: sysid i+1 -> port_base+min(i, 9)
                       faults={2: Faults(refuse_arming=True)},
                       params={"MIS_TAKEOFF_ALT": 5.0})
    async with FakeFleet(specs, seed=1) as fleet:                  # in an asyncio program, or
        ...                                                        # `with FakeFleet(specs) as fleet:`
        fleet.endpoints        # [Endpoint(sysid, bind=(host, port), gcs=(host, port), home=GeoPoint)]
        fleet.vehicle(1).commander.mode, .armed, .body.pos ...     # inspect one vehicle

    # MAVSDK: await mavsdk.add_any_connection("udpin://127.0.0.1:24540") per distinct gcs port.

- `fleet.VehicleSpec` (pydantic): sysid, gcs_port (where it sends; MAVSDK listens there),
  bind_port (0: a free one), home_offset_m (north, east of the fleet origin), faults
  (`Faults`), params (PX4 parameters at boot, names from `px4.PARAMS`).
- `fleet.sitl_specs(count, port_base, bind_base, single_port, spacing_m, faults, params)` lays
  out PX4 SITL instances as generated fleet files do; vehicles sending to one port (from
  instance 10 on, or all with `single_port`) share one socket.
- `fleet.FakeFleet(specs, origin=GeoPoint, clock=Clock, seed=int, tick_hz=50)`:
  ``async with`` / `open()`/`close()` on the running loop, or ``with`` / `start()`/`stop()` on
  a background thread. `fleet.serve()` runs it in the foreground until Ctrl-C/SIGTERM. Fault
  times count from open.
- `faults.Faults`: link_lost_at/link_back_at, packet_loss_pct, refuse_arming, refuse_offboard,
  ack_delay_s, gps_lost_at/gps_back_at, battery_pct. `fleet.vehicle(sysid).set_faults(Faults(...))`
  changes faults while flying (e.g. a link loss from `fleet.now()` + 1 s).
- `fleet.free_udp_ports(n)`: free ports from a block of its own, so tests never clash with a real SITL
  or each other.
- `autopilot.FakeAutopilot` (one vehicle, MAVLink side) and `commander.Commander` (its PX4
  logic, MAVLink-free) can be driven by hand with explicit times for unit tests.

Modules: autopilot (MAVLink), commander (modes, arming, failsafes), dynamics (point mass,
battery), params, faults, clock, fleet (sockets and the loop). This package hands no names on,
so that the fleet file's `sitl:` section can read `Faults` without loading MAVLink.
"""
