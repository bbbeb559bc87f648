version: 1
vehicles:
- name: drone-1
  url: udpin://127.0.0.1:20522
  sysid: 1
  home:
    east: -5.0
    north: -2.5
- name: drone-2
  url: udpin://127.0.0.1:20523
  sysid: 2
  home:
    east: 0.0
    north: -2.5
- name: drone-3
  url: udpin://127.0.0.1:20524
  sysid: 3
  home:
    east: 5.0
    north: -2.5
- name: drone-4
  url: udpin://127.0.0.1:20525
  sysid: 4
  home:
    east: -5.0
    north: 2.5
- name: drone-5
  url: udpin://127.0.0.1:20526
  sysid: 5
  home:
    east: 0.0
    north: 2.5
- name: drone-6
  url: udpin://127.0.0.1:20527
  sysid: 6
  home:
    east: 5.0
    north: 2.5
- name: drone-7
  url: udpin://127.0.0.1:20528
  sysid: 7
  home:
    east: -5.0
    north: 7.5
- name: drone-8
  url: udpin://127.0.0.1:20529
  sysid: 8
  home:
    east: 0.0
    north: 7.5
- name: drone-9
  url: udpin://127.0.0.1:20530
  sysid: 9
  home:
    east: 5.0
    north: 7.5
- name: drone-10
  url: udpin://127.0.0.1:20531
  sysid: 10
  home:
    east: -5.0
    north: 12.5
- name: drone-11
  url: udpin://127.0.0.1:20532
  sysid: 11
  home:
    east: 0.0
    north: 12.5
- name: drone-12
  url: udpin://127.0.0.1:20533
  sysid: 12
  home:
    east: 5.0
    north: 12.5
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
  altitude: 13.0
  size: 20.0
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
