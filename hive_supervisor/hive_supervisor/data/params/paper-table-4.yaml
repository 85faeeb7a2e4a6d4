# Table IV of Berman, Nagpal & Halasz: closed-loop parameters for uniform pollination in an
# unknown wind [1, -2] ft/s (scenario `wind`: N = 3000, 5 sorties, target 100, f1).
# Units: v ft/s, D ft^2/s, k_hov 1/s (shared by every row), x_B/y_B ft, r_v row number.
name: paper-table-4
description: Table IV, uniform pollination with wind, closed loop, N = 3000
sorties:
  - {v: 5.46, D: 3.00, k_hov: 1.25, x_B: -5.14, y_B: 49.80, r_v: 10}
  - {v: 5.48, D: 3.00, k_hov: 1.25, x_B: -3.67, y_B: 48.43, r_v: 10}
  - {v: 5.29, D: 3.00, k_hov: 1.24, x_B: -0.72, y_B: 49.24, r_v: 10}
  - {v: 4.40, D: 3.00, k_hov: 1.25, x_B: -0.42, y_B: 49.98, r_v: 10}
  - {v: 5.72, D: 3.67, k_hov: 1.25, x_B: 0.93, y_B: 49.03, r_v: 6}
