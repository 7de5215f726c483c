"""The paper's published simulation results (metres), for side-by-side comparison only."""

from __future__ import annotations

from labapp.ranging.estimators import paper_highlights
from labapp.simulate.scene import SIMULATION_PPF

# the paper's methods under their registry labels (PPF as in its simulations)
MAXIMUM, QUADRATIC_POS, PEAK_PROMINENCE, DELTA_PEAK = paper_highlights(SIMULATION_PPF)

# Table "P50, P95 and mean values ... when no noise is added" (maximum method)
P_VALUES = {
    0.05: {"mean": 1.5330, "p50": 0.4158, "p95": 5.1463},
    0.3: {"mean": 0.5462, "p50": 0.0293, "p95": 3.1489},
    0.9: {"mean": 0.0108, "p50": 0.0007, "p95": 0.0502},
}

# Table "SNR influence on the distance error", alpha = 0.3: method -> stat -> SNR (dB) -> value
SNR_DB = (0.1, 1.0, 3.0, 6.0, 10.0, 20.0, 60.0)
_SNR_ROWS = {
    MAXIMUM: {
        "mean": (1.223, 1.149, 0.879, 0.742, 0.626, 0.572, 0.547),
        "p50": (0.105, 0.107, 0.074, 0.054, 0.041, 0.036, 0.030),
        "p95": (5.776, 5.024, 4.039, 3.429, 3.275, 3.205, 3.149),
    },
    QUADRATIC_POS: {
        "mean": (0.673, 0.590, 0.424, 0.223, 0.103, 0.093, 0.090),
        "p50": (0.078, 0.074, 0.054, 0.042, 0.036, 0.030, 0.031),
        "p95": (2.844, 2.828, 2.754, 1.563, 0.663, 0.602, 0.581),
    },
    PEAK_PROMINENCE: {
        "mean": (0.465, 0.375, 0.262, 0.160, 0.099, 0.094, 0.086),
        "p50": (0.068, 0.063, 0.050, 0.037, 0.030, 0.024, 0.022),
        "p95": (2.340, 2.085, 1.490, 0.833, 0.358, 0.302, 0.263),
    },
    DELTA_PEAK: {
        "mean": (1.365, 1.229, 0.888, 0.556, 0.342, 0.268, 0.264),
        "p50": (0.121, 0.098, 0.055, 0.041, 0.030, 0.025, 0.024),
        "p95": (5.509, 5.003, 4.499, 3.382, 3.057, 2.678, 2.746),
    },
}
SNR_INFLUENCE = {m: {s: dict(zip(SNR_DB, v, strict=True)) for s, v in rows.items()}
                 for m, rows in _SNR_ROWS.items()}

# Table "Standard deviation and ... epsilon from Monte Carlo", receiver at 1.553 m, alpha 0.9.
# bandwidth (Hz) -> (epsilon, sigma) per SNR 20, 10, 6, 3, 1, 0 dB. The 20 kHz sigma at 6 dB is
# printed as 0.31 in the paper, out of line with its neighbours (0.021, 0.042): likely 0.031.
MONTE_CARLO_SNR_DB = (20.0, 10.0, 6.0, 3.0, 1.0, 0.0)
_MC = {
    10e3: ((0.044, 0.061, 0.063, 0.061, 0.049, 0.007), (0.024, 0.043, 0.058, 0.092, 0.277, 0.573)),
    20e3: ((0.001, 0.011, 0.008, 0.008, 0.029, 0.068), (0.004, 0.021, 0.31, 0.042, 0.300, 0.565)),
    30e3: ((0.0, 0.0, 0.0, 0.001, 0.020, 0.080), (0.001, 0.014, 0.020, 0.042, 0.316, 0.652)),
    40e3: ((0.001, 0.002, 0.004, 0.005, 0.029, 0.109), (0.001, 0.006, 0.014, 0.023, 0.435, 0.833)),
    50e3: ((0.001, 0.001, 0.001, 0.001, 0.053, 0.138), (0.001, 0.004, 0.008, 0.099, 0.550, 0.887)),
}
MONTE_CARLO = {bw: {s: {"epsilon": e, "sigma": g}
                    for s, e, g in zip(MONTE_CARLO_SNR_DB, eps, sig, strict=True)}
               for bw, (eps, sig) in _MC.items()}
