# The wind scenario (Section V-C of Berman, Nagpal & Halasz) with robot failures (issue 12).
# Units: lengths in ft, times in s, rates in 1/s; x points east, y north.
name: failures
description: >-
  Uniform pollination (target 100) under a light south-east wind of [1, -2] ft/s
  that only the micro model (the real swarm) feels; N = 3000 robots, 5 sorties,
  closed loop on the uploaded visits, one k_hov shared by all rows, objective f1.
  Robots fail at 1/600 per s (swarm.failure_rate): a failed robot stops, never returns,
  and its visits are never uploaded.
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
  robots: 3000                        # N (the paper also runs 1500)
  k_fly: 0.2                          # mean flower visit 5 s
  sortie_duration: 150                # t_s
  dt: 0.05                            # time step of both models
  failure_rate: 0.0016666666666666668 # 1/600 s: each robot fails at this rate (issue 12)
  start: hive_uniform
objective:
  metric: f1
  sorties: 5                          # beta
  targets: {uniform: 100}             # N^d_Vi for every flower cell
  shared_k_hov: true
  strategy: closed
bounds:                               # eqs. (20)-(21), Section V
  v: [1, 10]
  D: [3, 5]
  k_hov: [0.05, 1.25]
  x_B: [-44, 6]                       # [x_H - 50, x_H]
  y_B: [-50, 150]
  r_v: [1, 10]
wind: [1, -2]                         # v_w, ft/s; added to the robot velocity in the micro model only
