# A small scenario for the ROS 2 tests (tests/test_ros_*.py): the wind scenario's kind of
# field, shrunk so that a closed loop of 2 sorties over DDS takes seconds.
# Units: ft, s, 1/s; x east, y north.
name: ros_small
description: >-
  Test scenario: 60 x 40 ft section with 3 rows, 300 robots, 2 short sorties under a
  south-east wind [1, -2] ft/s, closed loop, objective f1.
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
