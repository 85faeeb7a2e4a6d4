# A small scenario for the ROS 2 tests (tests/test_ros_*.py): the wind scenario's kind of
# field, shrunk so that a closed loop of 2 sorties over DDS takes seconds.
# Units: ft, s, 1/s; x east, y north.
name: ros_small_battery
description: >-
  Test scenario for batched uploads (issue 12): ros_small (60 x 40 ft, 3 rows, 300 robots,
  2 sorties of 20 s, wind [1, -2] ft/s, closed loop, f1) with batteries of 10 +- 3 s, so that
  most robots land during a sortie.
units: {length: ft, time: s}
field:
  domain: {width: 60, height: 40}     # 15 x 10 = 150 cells of 4 ft
  origin: [0, 0]
  cell_size: 4
  hive: {center: [6, 20], size: [4, 8]}
  rows:
    count: 3
    first_x: 24
    width: 8
    pitch: 12
    y_extent: [0, 40]
    cultivars: [1, 2, 1]
swarm:
  robots: 300
  k_fly: 0.2
  sortie_duration: 20
  dt: 0.05
  start: hive_uniform
  battery:
    capacity: {mean: 10, sd: 3, min: 4}
    drain: {flying: 1.0, hovering: 0.5}
    return_speed: 5
    margin: 1
objective:
  metric: f1
  sorties: 2
  targets: {uniform: 20}
  shared_k_hov: true
  strategy: closed
bounds:
  v: [1, 10]
  D: [3, 5]
  k_hov: [0.05, 1.25]
  x_B: [-44, 6]
  y_B: [-30, 70]
  r_v: [1, 3]
wind: [1, -2]
