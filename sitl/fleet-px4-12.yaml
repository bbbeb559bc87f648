# Fleet/show file for 12 PX4 SITL instances 0..11 on a 4 x 3 grid 7.5 m apart
# (no `sitl:` section: they are started apart from `fly`).
#
# PX4 SITL instance i has MAV_SYS_ID i+1 and sends its API/offboard link to UDP 14540+i;
# instances 9, 10 and 11 all send to 14549 (one port, three sysids).
# All instances boot at PX4_HOME_LAT/LON/ALT unless told otherwise, and the planner needs each
# at its own home; this starts instance i at the home of vehicle i (see sitl/README.md):
#   clipswarm-gcs sitl px4 --fleet sitl/fleet-px4-12.yaml --build PX4-Autopilot/build/px4_sitl_default
# Add `sitl: {kind: px4, build: PATH}` to have `fly` start and stop them itself.
# Homes below are east/north metres from show.origin (PX4 SITL's default home).
version: 1

vehicles:
  - {name: px4-0, url: "udpin://127.0.0.1:14540", sysid: 1, home: {east: -11.25, north: -7.5}}
  - {name: px4-1, url: "udpin://127.0.0.1:14541", sysid: 2, home: {east: -3.75, north: -7.5}}
  - {name: px4-2, url: "udpin://127.0.0.1:14542", sysid: 3, home: {east: 3.75, north: -7.5}}
  - {name: px4-3, url: "udpin://127.0.0.1:14543", sysid: 4, home: {east: 11.25, north: -7.5}}
  - {name: px4-4, url: "udpin://127.0.0.1:14544", sysid: 5, home: {east: -11.25, north: 0}}
  - {name: px4-5, url: "udpin://127.0.0.1:14545", sysid: 6, home: {east: -3.75, north: 0}}
  - {name: px4-6, url: "udpin://127.0.0.1:14546", sysid: 7, home: {east: 3.75, north: 0}}
  - {name: px4-7, url: "udpin://127.0.0.1:14547", sysid: 8, home: {east: 11.25, north: 0}}
  - {name: px4-8, url: "udpin://127.0.0.1:14548", sysid: 9, home: {east: -11.25, north: 7.5}}
  - {name: px4-9, url: "udpin://127.0.0.1:14549", sysid: 10, home: {east: -3.75, north: 7.5}}
  - {name: px4-10, url: "udpin://127.0.0.1:14549", sysid: 11, home: {east: 3.75, north: 7.5}}
  - {name: px4-11, url: "udpin://127.0.0.1:14549", sysid: 12, home: {east: 11.25, north: 7.5}}

show:
  origin: {lat: 47.397742, lon: 8.545594, alt: 488.0}
  heading: 0.0
  plane: vertical
  center: [0.0, 10.0]
  altitude: 20.0
  size: 34.0            # formation points 3 + 2 x 2 = 7 m apart: the shared diamonds need 34 m
  hold: 10.0

limits:
  min_separation: 3.0
  tracking_allowance: 2.0  # true positions: PX4 SITL's were 1.5 m (5) and 2.1 m (12) off the plan, its
                          # estimate 0.4-1.3 m off the truth (SIH's GPS); `replay` says both
  max_speed_xy: 3.0       # the lag grows with speed: 12 vehicles tracked 0.64 m off at 5 m/s, 0.41 m at 3 (mean model)
  max_speed_up: 2.0
  max_speed_down: 1.5
  max_acceleration: 2.0   # with jerk 3 and 3 m/s, on the calibrated fake with its wander, worst tracking
  max_jerk: 3.0           # 0.77-0.99 m (5 vehicles), 0.91-0.97 m (12): scripts/tune_tracking.py
  min_altitude: 2.5
  max_altitude: 60.0
  geofence: [[-60, -40], [60, -40], [60, 60], [-60, 60]]

airframe:               # what the ground station knows of the vehicles, to fly them close to the plan
  drag: 1.0             # 1/s, linear drag per unit mass, fed forward as drag * velocity (SIH: SIH_KDV / SIH_MASS)
  lead_s: 0.1           # s the setpoint sent runs ahead of the plan: PX4 SITL followed 0.1 s late
