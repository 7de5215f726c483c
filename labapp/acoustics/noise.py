"""Additive white noise at a stated SNR, seeded.

SNR here is the window's signal power (mean square of the noise-free window, every path
included) over the noise power: `reference="window"`, the default everywhere.

The authors used MATLAB awgn(x, SNR) without 'measured', which takes the signal power as 1 W
(0 dBW) whatever it is (docs/reference.md section 2). Their Monte Carlo table is reproduced
closely if, in addition, their received amplitudes were 1/d rather than 1/(4 pi d) (as several
image-source tools scale them): `reference="paper"` is that convention on our 1/(4 pi d) scale, a
reference power of 1/(4 pi)^2. It exists to compare with the paper, not to measure with.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from labapp.config import ConfigError

SnrReference = Literal["window", "paper"]
PAPER_REFERENCE_POWER = 1.0 / (4.0 * math.pi) ** 2


def noise_sigma(windows: np.ndarray, snr_db: float, reference: SnrReference = "window"
                ) -> np.ndarray:
    """Noise standard deviation per window (shape windows.shape[:-1] + (1,))."""
    if not math.isfinite(snr_db):
        raise ConfigError(f"snr_db = {snr_db!r} is not allowed: it must be a finite number of dB.")
    w = np.asarray(windows, dtype=float)
    if reference == "window":
        power = np.mean(w * w, axis=-1, keepdims=True)
    elif reference == "paper":
        power = np.full((*w.shape[:-1], 1), PAPER_REFERENCE_POWER)
    else:
        raise ConfigError(f"snr reference = {reference!r} is not allowed: "
                         "it must be 'window' or 'paper'.")
    return np.sqrt(power / 10.0 ** (snr_db / 10.0))


def add_noise(windows: np.ndarray, snr_db: float, rng: np.random.Generator,
              reference: SnrReference = "window") -> np.ndarray:
    w = np.asarray(windows, dtype=float)
    return w + noise_sigma(w, snr_db, reference) * rng.standard_normal(w.shape)
