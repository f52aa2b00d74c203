"""The seed paper's published numbers, for side-by-side reports (never used as targets).

Keys are our controller names; values per table as printed in the seed.
"""

from __future__ import annotations

from typing import Any

#: Table 2: convergence time [s] of the position error, per initial-position case.
TABLE2: dict[str, dict[str, float]] = {
    "finite_time": {"seed_4_1_1_case1": 15.0, "seed_4_1_1_case2": 21.0},
    "fnhntsmc": {
        "seed_4_1_1_case1": 10.22,
        "seed_4_1_1_case2": 10.22,
        "seed_4_1_2_case1": 10.85,
        "seed_4_1_2_case2": 10.85,
    },
}
#: Table 3: convergence time [s] of the roll angle, per roll IC case.
TABLE3: dict[str, dict[str, float]] = {
    "finite_time": {"seed_4_1_3_case1": 1.81, "seed_4_1_3_case2": 2.45, "seed_4_1_3_case3": 2.79},
    "fnhntsmc": {"seed_4_1_3_case1": 1.12, "seed_4_1_3_case2": 1.12, "seed_4_1_3_case3": 1.12},
}
#: Table 5 (simulation): RMSE and ISE of x, y, z; IADU of u_z where the seed gives it.
TABLE5: dict[str, dict[str, Any]] = {
    "pid": {"rmse": (0.350, 0.238, 0.410), "ise": (9.800, 4.549, 13.43)},
    "ibsmc": {"rmse": (0.211, 0.122, 0.200), "ise": (3.575, 0.819, 3.216), "iadu_uz": 5.12},
    "cntsmc_ctc": {"rmse": (0.164, 0.101, 0.178), "ise": (2.171, 1.198, 2.544)},
    "fnhntsmc": {"rmse": (0.113, 0.074, 0.100), "ise": (1.029, 0.438, 0.813), "iadu_uz": 1.15},
}
#: Table 6 (rig, 140 g load): ISE and IADU of phi, theta, psi. The seed's "CTC" [14] is our
#: cntsmc_ctc run attitude-only (its attitude loop is the continuous twisting controller).
TABLE6: dict[str, dict[str, tuple[float, float, float]]] = {
    "cntsmc_ctc": {"ise": (0.089, 0.076, 0.023), "iadu": (3.02, 1.82, 0.81)},
    "rbssmc": {"ise": (0.091, 0.082, 0.035), "iadu": (4.92, 2.18, 1.01)},
    "ranftsmc": {"ise": (0.048, 0.034, 0.013), "iadu": (1.52, 1.35, 0.65)},
    "fnhntsmc": {"ise": (0.033, 0.032, 0.012), "iadu": (1.12, 1.33, 0.25)},
}
#: Table 7 (outdoor flight): ISE of x, y, z and the RPD of FCS4 against FCS1.
TABLE7: dict[str, dict[str, tuple[float, float, float]]] = {
    "pid": {"ise": (5.97, 6.24, 2.59)},
    "fnhntsmc": {"ise": (1.90, 0.44, 1.27), "rpd": (68.17, 92.94, 50.69)},
}
