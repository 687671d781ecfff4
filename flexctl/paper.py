"""Published values of the paper (docs/paper-values.md), for side-by-side reports and tests.

Units as printed: Table 3 in mm, Table 4 in degrees, times in seconds. The paper
does not state the units of its Table 6 SSE values.
"""

from __future__ import annotations

TABLE3_MM = (
    (-431.0, -150.0, 452.1),
    (-444.1, -128.5, 452.2),
    (-468.1, -130.5, 452.2),
    (-478.7, -149.2, 452.1),
)

TABLE4_DEG = (
    (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    (-2.7887, 0.8457, -0.8627, 21.5662, -2.0823, 21.5674),
    (-2.4565, 4.1385, -4.2978, -80.2392, -2.3538, 80.2373),
    (-0.1005, 6.3281, -6.6750, -140.7006, -0.3724, 145.6874),
)

V_MAX_RAD_S = 1.0
PSO_TIMES_S = (11.3831, 4.2968, 14.2823)  # section 5.1, total 29.9622
GA_TIMES_S = (7.3008, 2.5050, 4.2507)  # section 5.1, total 14.0565

TABLE5_PSO_S = (14.02, 14.25, 13.89, 18.23, 29.96, 15.31, 13.68, 14.12, 17.88, 15.55)
TABLE5_GA_S = (14.98, 14.32, 15.01, 14.24, 14.06, 16.94, 18.55, 13.62, 17.50, 14.22)

SECTION52 = {"K_nm_rad": 1.0e4, "Np": 30, "Nc": 5, "k_max": 705, "T_s": 0.02, "pd_substeps": 30}

TABLE6 = {
    "pd": {"terminal": 1841.9, "joints": (0.1314, 0.1093, 0.1223, 59.6714, 0.1080, 59.5849)},
    "hierarchical": {"terminal": 1221.2, "joints": (0.0782, 0.0857, 0.0959, 45.0875, 0.0622, 45.0228)},
    "improvement_pct": {"terminal": 33.70, "joints": (40.49, 21.59, 21.58, 24.44, 42.41, 24.44)},
    "units": "unstated in the paper",
}

CASES = {"noise_uniform_rad": 0.001, "disturbance_rad": 0.005, "disturbance_duration_s": 1.0}
