# Non-uniform pollination (Section V-B of Berman, Nagpal & Halasz).
# Units: lengths in ft, times in s, rates in 1/s; x points east, y north.
name: nonuniform
description: >-
  Twice as many visits on cultivar 1 as on cultivar 2: targets 100 and 50 visits
  per flower cell, N = 1500 robots, 3 sorties, open loop, one k_hov per row,
  objective f3.
units: {length: ft, time: s}
field:
  domain: {width: 140, height: 100}   # the modelled section of the orchard
  origin: [0, 0]                      # south-west corner
  cell_size: 4                        # l: localisation cell side -> 35 x 25 = 875 cells
  hive: {center: [6, 50], size: [4, 12]}   # (x_H, y_H); 4 ft along x, 12 ft along y
  rows:
    count: 10                         # Q
    first_x: 24                       # x_H + 2 (half hive width) + d_H (16 ft)
    width: 8                          # plant width along x
    pitch: 12                         # d_P,x
    y_extent: [0, 100]                # plants 6 ft long at 6 ft pitch: a continuous hedge
    cultivars: [1, 2, 1, 2, 1, 2, 1, 2, 1, 2]
swarm:
  robots: 1500                        # N
  k_fly: 0.2                          # mean flower visit 5 s
  sortie_duration: 150                # t_s
  dt: 0.05                            # time step of both models
  start: hive_uniform
objective:
  metric: f3
  sorties: 3                          # beta
  targets:
    per_cultivar: {1: 100, 2: 50}     # N^d_Vi on cultivar 1 and 2 cells
  shared_k_hov: false                 # k_hov,j per row j
  strategy: open
bounds:                               # eqs. (20)-(21), Section V
  v: [1, 10]
  D: [3, 5]
  k_hov: [0.05, 1.25]
  x_B: [-44, 6]                       # [x_H - 50, x_H]
  y_B: [-50, 150]
  r_v: [1, 10]
