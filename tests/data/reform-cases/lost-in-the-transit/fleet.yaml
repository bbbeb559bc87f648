version: 1
vehicles:
- name: drone-1
  url: udpin://127.0.0.1:20256
  sysid: 1
  home:
    east: -5.0
    north: -2.5
- name: drone-2
  url: udpin://127.0.0.1:20257
  sysid: 2
  home:
    east: 0.0
    north: -2.5
- name: drone-3
  url: udpin://127.0.0.1:20258
  sysid: 3
  home:
    east: 5.0
    north: -2.5
- name: drone-4
  url: udpin://127.0.0.1:20259
  sysid: 4
  home:
    east: -5.0
    north: 2.5
- name: drone-5
  url: udpin://127.0.0.1:20260
  sysid: 5
  home:
    east: 0.0
    north: 2.5
show:
  origin:
    lat: 47.397742
    lon: 8.545594
    alt: 488.0
  plane: vertical
  heading: 0
  center:
  - 0
  - 8
  altitude: 7.5
  size: 9.0
  hold: 3.0
  layer_spacing: 2.5
limits:
  min_separation: 2.0
  max_speed_xy: 4
  max_speed_up: 3
  max_speed_down: 3
  max_acceleration: 3
  max_jerk: 6
  min_altitude: 2.5
  max_altitude: 40
