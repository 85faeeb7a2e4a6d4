# Table II of Berman, Nagpal & Halasz: parameters optimised for uniform pollination
# (scenario `uniform`: N = 1500, 3 sorties, target 100, f2; the paper reports f2 = 0.958).
# Units: v ft/s, D ft^2/s, k_hov 1/s (one rate shared by every row), x_B/y_B ft, r_v row number.
name: paper-table-2
description: Table II, uniform pollination (paper reports f2 = 0.958)
sorties:
  - {v: 6.03, D: 3.00, k_hov: 1.02, x_B: -13.79, y_B: 70.11, r_v: 3}
  - {v: 5.67, D: 3.24, k_hov: 1.15, x_B: -8.77, y_B: 50.36, r_v: 10}
  - {v: 5.59, D: 3.20, k_hov: 1.25, x_B: -9.70, y_B: 42.24, r_v: 6}
