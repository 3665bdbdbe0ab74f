"""The thesis' numbers (Chapter 6) that the default fan is calibrated to and compared with.

Transcribed from ``../shared/seed/000_58cc1252fbdef878.txt``: Table 6-1 (random
mistuning, 1,000 discs per range), Tables 6-10 to 6-13 (nominal AF of the deterministic
patterns), Table 6-14 (worst of 100 +-0.5 % perturbations) and Table 6-15 (worst of 100
random rearrangements). Engine orders 3, 6, 13; loss factor 0.003; 26 blades.
"""

ENGINE_ORDERS = (3, 6, 13)

#: Table 6-1 ranges (fractions) and, per EO, (max, min, mean) of the blade AF.
RANGES = (0.005, 0.01, 0.015, 0.02, 0.05, 0.10, 0.15, 0.20, 0.30, 0.40)
TABLE_6_1 = {
    3: [
        (2.02, 0.29, 0.86),
        (1.99, 0.25, 0.76),
        (1.94, 0.28, 0.77),
        (1.92, 0.28, 0.80),
        (1.64, 0.29, 0.88),
        (1.55, 0.34, 0.93),
        (1.48, 0.29, 0.95),
        (1.44, 0.34, 0.95),
        (1.38, 0.36, 0.95),
        (1.35, 0.31, 0.93),
    ],
    6: [
        (1.67, 0.31, 0.85),
        (1.70, 0.29, 0.81),
        (1.61, 0.29, 0.81),
        (1.56, 0.27, 0.83),
        (1.43, 0.32, 0.89),
        (1.39, 0.35, 0.94),
        (1.37, 0.35, 0.95),
        (1.36, 0.39, 0.96),
        (1.33, 0.40, 0.95),
        (1.32, 0.38, 0.94),
    ],
    13: [
        (1.44, 0.30, 0.88),
        (1.62, 0.24, 0.85),
        (1.68, 0.24, 0.85),
        (1.66, 0.24, 0.86),
        (1.59, 0.25, 0.91),
        (1.53, 0.28, 0.94),
        (1.47, 0.33, 0.95),
        (1.47, 0.33, 0.96),
        (1.42, 0.35, 0.96),
        (1.41, 0.35, 0.93),
    ],
}

#: The deterministic patterns of Tables 6-10 to 6-14 as (name, family, parameters).
#: Damaged blades sit on a seeded random +-5 % base (the thesis' base is unknown).
DAMAGED_BASE = {"base": 0.05, "seed": 13}
PATTERNS = (
    [(f"alternate ±{a * 100:g} %", "alternate", {"high": a}) for a in
     (0.005, 0.025, 0.05, 0.10, 0.15, 0.20, 0.40)]
    + [(f"harmonic n=1 ±{a * 100:g} %", "harmonic", {"harmonic": 1, "amplitude": a}) for a in
       (0.005, 0.05, 0.15, 0.20, 0.40)]
    + [(f"harmonic n={n} ±{a * 100:g} %", "harmonic", {"harmonic": n, "amplitude": a})
       for n in (2, 3, 4) for a in (0.005, 0.15, 0.40)]
    + [(f"linear ±{a * 100:g} %", "linear", {"amplitude": a}) for a in
       (0.005, 0.05, 0.15, 0.20, 0.30, 0.40)]
    + [(f"{m} damaged blade{'s' if m > 1 else ''} {dev * 100:g} %", "damaged",
        {"n_damaged": m, "deviation": dev, **DAMAGED_BASE})
       for m in (1, 2, 3) for dev in (0.15, 0.20, 0.40)]
)  # fmt: skip

#: Tables 6-10 to 6-13: nominal AF (3EO, 6EO, 13EO) by pattern name.
NOMINAL = {
    "alternate ±0.5 %": (1.204, 1.042, 1.179),
    "alternate ±5 %": (1.054, 1.015, 1.068),
    "alternate ±10 %": (1.039, 1.020, 1.013),
    "alternate ±15 %": (1.045, 1.037, 1.011),
    "alternate ±20 %": (1.046, 1.042, 1.024),
    "alternate ±40 %": (1.042, 1.044, 1.038),
    "harmonic n=1 ±0.5 %": (1.020, 1.230, 1.140),
    "harmonic n=1 ±5 %": (1.080, 1.290, 1.280),
    "harmonic n=1 ±15 %": (1.130, 1.120, 1.240),
    "harmonic n=1 ±20 %": (1.170, 1.050, 1.210),
    "harmonic n=1 ±40 %": (1.150, 1.050, 1.150),
    "harmonic n=2 ±0.5 %": (1.070, 1.370, 1.296),
    "harmonic n=2 ±15 %": (1.160, 1.150, 1.180),
    "harmonic n=2 ±40 %": (1.146, 1.160, 1.200),
    "harmonic n=3 ±0.5 %": (1.220, 1.298, 1.343),
    "harmonic n=3 ±15 %": (1.170, 1.160, 1.210),
    "harmonic n=3 ±40 %": (1.070, 1.070, 1.070),
    "harmonic n=4 ±0.5 %": (1.108, 1.269, 1.350),
    "harmonic n=4 ±15 %": (1.158, 1.120, 1.185),
    "harmonic n=4 ±40 %": (1.120, 1.130, 1.100),
    "linear ±0.5 %": (1.250, 1.110, 1.210),
    "linear ±5 %": (0.920, 0.980, 1.180),
    "linear ±15 %": (1.170, 0.960, 1.130),
    "linear ±20 %": (1.130, 0.990, 0.980),
    "linear ±30 %": (1.080, 1.010, 1.000),
    "linear ±40 %": (1.040, 1.020, 1.010),
    "1 damaged blade 15 %": (1.380, 1.090, 1.410),
    "1 damaged blade 20 %": (1.380, 1.090, 1.410),
    "1 damaged blade 40 %": (1.363, 1.164, 1.405),
    "2 damaged blades 15 %": (1.330, 1.100, 1.360),
    "2 damaged blades 20 %": (1.326, 1.165, 1.361),
    "2 damaged blades 40 %": (1.326, 1.165, 1.361),
    "3 damaged blades 15 %": (1.330, 1.150, 1.320),
    "3 damaged blades 20 %": (1.326, 1.165, 1.313),
    "3 damaged blades 40 %": (1.326, 1.165, 1.311),
}

#: Table 6-14: % diff (worst of 100 +-0.5 % perturbations / nominal - 1), per EO.
PERTURBED_PCT = {
    "alternate ±0.5 %": (60.96, 38.29, 36.30),
    "alternate ±2.5 %": (45.37, 38.61, 61.06),
    "alternate ±5 %": (48.58, 42.96, 66.76),
    "alternate ±10 %": (47.26, 40.20, 84.16),
    "alternate ±15 %": (49.77, 41.36, 84.61),
    "alternate ±20 %": (46.47, 42.17, 88.68),
    "alternate ±40 %": (57.10, 52.68, 92.29),
    "harmonic n=1 ±0.5 %": (40.78, 24.44, 19.91),
    "harmonic n=1 ±5 %": (28.70, 19.38, 7.03),
    "harmonic n=1 ±15 %": (13.06, 4.50, 7.27),
    "harmonic n=1 ±20 %": (0.85, 17.14, 14.88),
    "harmonic n=1 ±40 %": (5.65, 9.62, 5.91),
    "linear ±0.5 %": (38.02, 29.39, 14.88),
    "linear ±5 %": (51.09, 31.63, 16.95),
    "linear ±15 %": (4.39, 6.17, 2.26),
    "linear ±20 %": (1.77, 8.08, 25.00),
    "linear ±40 %": (4.09, 2.20, 6.46),
    "1 damaged blade 15 %": (9.64, 14.59, 4.16),
    "1 damaged blade 40 %": (10.42, 7.23, 4.56),
    "3 damaged blades 15 %": (16.24, 8.00, 10.30),
    "3 damaged blades 40 %": (16.59, 6.61, 10.89),
}
#: Table 6-14, its best / worst random patterns: (EO, range, w random, w/o, % diff).
PERTURBED_EXTREMES = {
    "best random ±0.5 %": (3, 0.005, 1.783, 1.112, 60.35),
    "worst random ±0.5 %": (3, 0.005, 1.950, 2.020, -3.47),
    "best random ±15 %": (6, 0.15, 1.230, 1.031, 19.30),
    "worst random ±15 %": (6, 0.15, 1.380, 1.373, 0.51),
    "best random ±40 %": (6, 0.40, 1.143, 1.040, 9.91),
    "worst random ±40 %": (6, 0.40, 1.371, 1.332, 2.93),
}

#: Table 6-15: worst of 100 random rearrangements: (permuted, original, % diff) per EO
#: for the damaged patterns; the random extremes as (EO, range, permuted, original, %).
PERMUTED_EXTREMES = {
    "best random ±0.5 %": (3, 0.005, 1.919, 1.110, 72.87),
    "worst random ±0.5 %": (3, 0.005, 1.751, 2.020, -13.31),
    "best random ±15 %": (6, 0.15, 1.331, 1.031, 29.13),
    "worst random ±15 %": (6, 0.15, 1.388, 1.373, 1.09),
    "best random ±40 %": (6, 0.40, 1.237, 1.040, 18.95),
    "worst random ±40 %": (6, 0.40, 1.346, 1.332, 1.05),
}
PERMUTED_DAMAGED = {
    "1 damaged blade 15 %": ((1.446, 1.380, 4.78), (1.520, 1.090, 39.45), (1.552, 1.410, 10.07)),
    "1 damaged blade 40 %": ((1.446, 1.363, 6.09), (1.522, 1.164, 30.76), (1.552, 1.405, 10.46)),
    "3 damaged blades 15 %": ((1.375, 1.330, 3.38), (1.378, 1.150, 19.83), (1.552, 1.320, 17.58)),
    "3 damaged blades 40 %": ((1.377, 1.326, 3.85), (1.371, 1.165, 17.68), (1.551, 1.311, 18.31)),
}
