# The paper's uniform case (Section V-A) on a field 16x the paper's area, for the
# planning-scale benchmarks (`pollinate bench`): the paper's rows and spacing (8 ft rows at a
# 12 ft pitch from x = 24 ft, two alternating cultivars, l = 4 ft cells) on 560 x 400 ft,
# hive at the middle of the west edge, N scaled with the area (1500 x 16).
# Units: lengths in ft, times in s, rates in 1/s; x points east, y north.
name: field-16x
description: >-
  Uniform pollination of 45 alternating rows of two rabbiteye blueberry cultivars on
  560 x 400 ft (14000 cells, 16x the paper's field), target 100 visits per flower
  cell, N = 24000 robots, 3 sorties, open loop, one k_hov shared by all rows, objective f2.
units: {length: ft, time: s}
field:
  domain: {width: 560, height: 400}
  origin: [0, 0]                      # south-west corner
  cell_size: 4                        # l -> 140 x 100 = 14000 cells
  hive: {center: [6, 200], size: [4, 12]}   # the paper's hive, middle of the west edge
  rows:
    count: 45                        # Q: the last row's east edge is the domain's
    first_x: 24                       # x_H + 2 + d_H (16 ft), as the paper's field
    width: 8
    pitch: 12
    y_extent: [0, 400]
    cultivars: [1, 2, 1, 2, 1, 2, 1, 2, 1, 2, 1, 2, 1, 2, 1, 2, 1, 2, 1, 2, 1, 2, 1, 2, 1, 2, 1, 2, 1, 2, 1, 2, 1, 2, 1, 2, 1, 2, 1, 2, 1, 2, 1, 2, 1]
swarm:
  robots: 24000                      # N = 1500 x area / (140 x 100 ft)
  k_fly: 0.2
  sortie_duration: 150
  dt: 0.05
  start: hive_uniform
objective:
  metric: f2
  sorties: 3
  targets: {uniform: 100}
  shared_k_hov: true
  strategy: open
bounds:                               # eqs. (20)-(21): the paper's, y_B and r_v spanning this field
  v: [1, 10]
  D: [3, 5]
  k_hov: [0.05, 1.25]
  x_B: [-44, 6]                       # [x_H - 50, x_H]
  y_B: [-50, 450]
  r_v: [1, 45]
