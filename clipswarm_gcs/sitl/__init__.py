"""The SITL wing: simulated vehicles to fly the ground station against, and the fleet file's `sitl:` section.

The product (the fleet file's schema, planning, flying) imports nothing of it: the pipeline and
the command line reach it only when a fleet file asks for simulated vehicles. It imports the
product's shared pieces: `clipswarm_gcs.px4` (PX4's constants), `clipswarm_gcs.frames` (PX4's
earth model, the one both sides of the link use) and the fleet file's schema.

- `section`: the `sitl:` section (fake or PX4 SITL, faults, parameters), and the vehicles laid
  out for a file that lists none; the built-in demo fleet.
- `layout`: where the vehicles of a generated SITL fleet talk and stand (PX4 SITL's numbering).
- `launch`: what a section starts: a fake fleet, or PX4 SITL instances.
- `fake`: the fake PX4 (autopilot, commander, dynamics, faults, parameters, clock, fleet).
- `px4_fleet`: PX4 SITL SIH instances started at the fleet file's homes, stopped by PID.
- `fidelity`: how faithfully the fake flies recorded PX4 setpoint streams.
"""
