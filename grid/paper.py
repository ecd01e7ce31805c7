"""The paper's single-run values (its Tables 1 and 2), for side-by-side comparison only."""

from __future__ import annotations

#: Table 1: regime name -> (ACC, MSE*, MSEq).
TABLE1: dict[str, tuple[float, float, float]] = {
    "policy": (0.86, 38.27, 1047.29),
    "random": (0.86, 1325.97, 992.33),
    "expert": (0.14, 19.74, 4808.63),
    "random+policy": (0.43, 400.01, 594.44),
    "random+expert": (0.86, 438.13, 768.79),
    "policy+expert": (1.00, 0.0019, 1100.96),
    "random+policy+expert": (0.86, 241.59, 693.63),
    "supervised": (1.0, 5791.49, 4973.93),
}

#: Table 2: base name -> regime name -> (EPI as the paper writes it, MSE*, MSEq).
TABLE2: dict[str, dict[str, tuple[str, float, float]]] = {
    "supervised": {
        "policy": ("settles at 23%", 7322.61, 5185.93),
        "random": ("7220", 304.08, 259.00),
        "expert": ("settles at 22%", 1396.22, 4232.36),
        "random+policy": ("9110", 226.09, 327.16),
        "random+expert": ("5680", 101.39, 211.06),
        "policy+expert": ("3320", 0.0036, 1823.15),
        "random+policy+expert": ("does not settle", 1077.19, 3704.49),
        "supervised": ("1300", 2937.29, 5662.49),
    },
    "policy+expert": {
        "policy": ("settles at 0%", 4311.63, 2495.82),
        "random": ("9390", 12.72, 13.28),
        "expert": ("settles at 0%", 370.84, 755.29),
        "random+policy": ("4670", 61.88, 74.32),
        "random+expert": ("11780", 2.11, 11.02),
        "policy+expert": ("1590", 1.77, 527.52),
        "random+policy+expert": ("3890", 463.58, 205.75),
        "supervised": ("60", 3665.87, 3233.46),
    },
}
