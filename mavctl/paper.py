"""The published results of Cheng & Deng (2011), transcribed from the paper.

Reference data only: the tests and the reports compare mavctl's results with these
numbers.  Keyed by the bundled vehicle names.
"""

from __future__ import annotations

#: Table III: nondimensional stability derivatives.
TABLE_III: dict[str, dict[str, float]] = {
    "fruit_fly": {"X_u": -1.48, "Y_v": -1.39, "Z_w": -1.58, "L_p": -0.56, "L_v": 0.87, "M_q": -0.19,
                  "M_u": -0.92, "N_r": -1.36},
    "hawkmoth": {"X_u": -1.97, "Y_v": -0.78, "Z_w": -1.51, "L_p": -0.81, "L_v": 0.45, "M_q": -0.13,
                 "M_u": -1.13, "N_r": -1.71},
    "stalk_eyed_fly": {"X_u": -1.52, "Y_v": -1.43, "Z_w": -1.62, "L_p": -0.89, "L_v": 2.37, "M_q": -0.31,
                       "M_u": -2.52, "N_r": -2.17},
    "bumblebee": {"X_u": -1.79, "Y_v": -1.05, "Z_w": -1.56, "L_p": -0.81, "L_v": 1.03, "M_q": -0.19,
                  "M_u": -1.74, "N_r": -1.81},
}

#: Table IV: dimensional eigenvalues [1/s] by mode number (the upper member of a pair).
TABLE_IV: dict[str, dict[int, complex]] = {
    "fruit_fly": {1: -39.15, 2: 14.17 + 30.62j, 3: -5.11, 4: -143.02, 5: 9.12 + 34.85j, 6: -43.30},
    "hawkmoth": {1: -13.66, 2: 4.49 + 10.37j, 3: -2.24, 4: -27.42, 5: 1.15 + 6.95j, 6: -15.16},
    "stalk_eyed_fly": {1: -22.20, 2: 9.10 + 18.03j, 3: -2.66, 4: -53.24, 5: 7.87 + 18.82j, 6: -21.14},
    "bumblebee": {1: -23.11, 2: 8.56 + 18.20j, 3: -2.59, 4: -55.37, 5: 4.01 + 12.79j, 6: -15.59},
}

#: Table IV: nondimensional eigenvalues λ/n, as printed (two significant figures).
TABLE_IV_NONDIMENSIONAL: dict[str, dict[int, complex]] = {
    "fruit_fly": {1: -0.18, 2: 0.067 + 0.14j, 3: -0.024, 4: -0.67, 5: 0.043 + 0.16j, 6: -0.20},
    "hawkmoth": {1: -0.53, 2: 0.17 + 0.40j, 3: -0.09, 4: -1.05, 5: 0.04 + 0.27j, 6: -0.58},
    "stalk_eyed_fly": {1: -0.13, 2: 0.05 + 0.11j, 3: -0.02, 4: -0.31, 5: 0.05 + 0.11j, 6: -0.12},
    "bumblebee": {1: -0.15, 2: 0.06 + 0.12j, 3: -0.02, 4: -0.36, 5: 0.03 + 0.08j, 6: -0.10},
}

#: Table V: nondimensional eigenvectors, (magnitude, phase in degrees) per state, by mode.
TABLE_V: dict[str, dict[int, dict[str, tuple[float, float]]]] = {
    "fruit_fly": {
        1: {"u": (0.21, 180), "w": (0, 0), "q": (0.19, 180), "theta_b": (1, 0)},
        2: {"u": (0.20, -58), "w": (0, 0), "q": (0.16, 65), "theta_b": (1, 0)},
        3: {"u": (0, 0), "w": (1, 0), "q": (0, 0), "theta_b": (0, 0)},
        4: {"v": (0.05, 0), "p": (0.67, 180), "r": (0.83, 0), "phi_b": (1, 0)},
        5: {"v": (0.19, 111), "p": (0.17, 75), "r": (0.04, -53), "phi_b": (1, 0)},
        6: {"v": (0.19, 0), "p": (0.20, 180), "r": (0.20, 180), "phi_b": (1, 0)},
    },
    "hawkmoth": {
        1: {"u": (0.41, 180), "w": (0, 0), "q": (0.53, 180), "theta_b": (1, 0)},
        2: {"u": (0.35, -54), "w": (0, 0), "q": (0.43, 67), "theta_b": (1, 0)},
        3: {"u": (0, 0), "w": (1, 0), "q": (0, 0), "theta_b": (0, 0)},
        4: {"v": (0.17, 0), "p": (1.05, 180), "r": (4.24, 0), "phi_b": (1, 0)},
        5: {"v": (0.56, 108), "p": (0.29, 81), "r": (0.01, -33), "phi_b": (1, 0)},
        6: {"v": (0.32, 0), "p": (0.58, 180), "r": (0.11, 180), "phi_b": (1, 0)},
    },
    "stalk_eyed_fly": {
        1: {"u": (0.22, 180), "w": (0, 0), "q": (0.13, 180), "theta_b": (1, 0)},
        2: {"u": (0.20, -57), "w": (0, 0), "q": (0.12, 63), "theta_b": (1, 0)},
        3: {"u": (0, 0), "w": (1, 0), "q": (0, 0), "theta_b": (0, 0)},
        4: {"v": (0.08, 0), "p": (0.31, 180), "r": (0.92, 0), "phi_b": (1, 0)},
        5: {"v": (0.20, 118), "p": (0.12, 67), "r": (0.05, -68), "phi_b": (1, 0)},
        6: {"v": (0.23, 0), "p": (0.12, 180), "r": (0.15, 180), "phi_b": (1, 0)},
    },
    "bumblebee": {
        1: {"u": (0.11, 180), "w": (0, 0), "q": (0.15, 180), "theta_b": (1, 0)},
        2: {"u": (0.10, -57), "w": (0, 0), "q": (0.13, 65), "theta_b": (1, 0)},
        3: {"u": (0, 0), "w": (1, 0), "q": (0, 0), "theta_b": (0, 0)},
        4: {"v": (0.04, 0), "p": (0.36, 180), "r": (0.65, 0), "phi_b": (1, 0)},
        5: {"v": (0.15, 114), "p": (0.09, 73), "r": (0.03, -55), "phi_b": (1, 0)},
        6: {"v": (0.16, 0), "p": (0.10, 180), "r": (0.09, 180), "phi_b": (1, 0)},
    },
}
