# Table III of Berman, Nagpal & Halasz: parameters optimised for non-uniform pollination
# (scenario `nonuniform`: N = 1500, 3 sorties, targets 100 on cultivar 1 / 50 on cultivar 2, f3).
# Units: v ft/s, D ft^2/s, k_hov 1/s (one per row, rows 1..10 west to east), x_B/y_B ft, r_v row number.
name: paper-table-3
description: Table III, non-uniform pollination (cultivar 1 twice cultivar 2)
sorties:
  - {v: 7.11, D: 4.44, k_hov: [0.37, 0.29, 0.67, 0.32, 0.85, 0.48, 1.19, 0.79, 1.18, 0.68], x_B: -13.91, y_B: 68.13, r_v: 6}
  - {v: 8.72, D: 3.19, k_hov: [0.45, 0.32, 0.82, 0.36, 0.76, 0.29, 0.68, 0.28, 1.04, 0.44], x_B: -9.89, y_B: 29.25, r_v: 4}
  - {v: 3.83, D: 3.70, k_hov: [0.29, 0.21, 0.61, 0.46, 1.07, 0.65, 1.21, 0.61, 1.21, 0.65], x_B: -5.51, y_B: 48.71, r_v: 6}
