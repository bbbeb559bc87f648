# Fleet/show file for the fake PX4 fleet (clipswarm_gcs.sitl.fake): 8 vehicles, the demo default.
# `clipswarm-gcs plan` without --fleet uses exactly this (sitl.section.demo_fleet(); a test keeps them equal).
#
# Frames: the show frame is ENU metres at show.origin (x east, y north, z up). A home is where the
# vehicle boots and lands: the origin of its PX4 local NED frame (x north, y east, z down).
version: 1

# Simulated fleet: PX4 SITL layout, instance i -> sysid i+1, API link on UDP 14540+i.
# `faults` maps a sysid (or name, or `all` for every vehicle) to fault settings of the fake autopilot,
# e.g. {all: {packet_loss_pct: 5}, 3: {link_lost_at: 12}}.
sitl: {kind: fake, count: 8, port_base: 14540, single_port: false, seed: 0, spacing: 7.5, faults: {}}

vehicles:   # leave out to have sitl.count vehicles generated on a sitl.spacing grid
  - {name: drone-1, url: "udpin://127.0.0.1:14540", sysid: 1, home: {east: -7.5, north: -7.5}}
  - {name: drone-2, url: "udpin://127.0.0.1:14541", sysid: 2, home: {east: 0, north: -7.5}}
  - {name: drone-3, url: "udpin://127.0.0.1:14542", sysid: 3, home: {east: 7.5, north: -7.5}}
  - {name: drone-4, url: "udpin://127.0.0.1:14543", sysid: 4, home: {east: -7.5, north: 0}}
  - {name: drone-5, url: "udpin://127.0.0.1:14544", sysid: 5, home: {east: 0, north: 0}}
  - {name: drone-6, url: "udpin://127.0.0.1:14545", sysid: 6, home: {east: 7.5, north: 0}}
  - {name: drone-7, url: "udpin://127.0.0.1:14546", sysid: 7, home: {east: -7.5, north: 7.5}}
  - {name: drone-8, url: "udpin://127.0.0.1:14547", sysid: 8, home: {east: 0, north: 7.5}}

show:
  origin: {lat: 47.397742, lon: 8.545594, alt: 488.0}   # PX4 SITL's default home
  heading: 0.0          # degrees clockwise from north; a vertical shape faces viewers looking this way
  plane: vertical       # or horizontal (lying flat at `altitude`, canvas-up along the heading)
  center: [0.0, 0.0]    # east, north of the shape's centre (m)
  altitude: 25.0        # altitude of the shape's centre (m)
  size: 30.0            # span of the shape's larger side (m)
  layer_spacing: 4.0    # between layers that keep crossing vehicles apart (>= min_separation)
  hold: 10.0            # seconds in each formation
  sample_hz: 10.0       # stored trajectory rate (>= 10)
  csv_fps: 4.0          # Skybrush CSV export rate

limits:                 # Skybrush Studio's safety-check defaults, but acceleration and jerk (see below)
  min_separation: 3.0   # m, centre to centre, that the vehicles must keep
  tracking_allowance: 1.0 # m each may be off its setpoint: setpoints kept 3 + 2 x 1 = 5 m apart
  max_speed_xy: 3.0     # m/s: faster, PX4 lags further behind (0.64 m at 5 m/s, 0.41 m at 3: scripts/tune_tracking.py)
  max_speed_up: 2.0     # m/s
  max_speed_down: 1.5   # m/s: PX4 descends no faster (MPC_Z_VEL_MAX_DN)
  max_acceleration: 2.0 # m/s^2: with jerk 3, PX4 tracks within 1 m (scripts/tune_tracking.py)
  max_jerk: 3.0         # m/s^3 (planning only)
  min_altitude: 2.5     # m: below it, vertical motion only
  max_altitude: 150.0   # m
  geofence: null        # or [[east, north], ...] polygon (m)

airframe:               # what the ground station knows of the vehicles, to fly them close to the plan
  drag: 1.0             # 1/s, linear drag per unit mass, fed forward as drag * velocity (SIH: SIH_KDV / SIH_MASS)
  lead_s: 0.1           # s the setpoint sent runs ahead of the plan: PX4 SITL followed 0.1 s late
