"""Helpers of the simulation studies: the ADC range of a study and its batch seeds (the
batches themselves run in labapp.jobs)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from labapp.acoustics.noise import SnrReference, noise_sigma


def full_scale_v(clean: np.ndarray, snr_db: Sequence[float | None],
                 reference: SnrReference = "window") -> float:
    """A fixed ADC range for a study: the loudest clean sample plus 4 sigma of the worst noise."""
    worst = max((float(noise_sigma(clean, s, reference).max()) for s in snr_db if s is not None),
                default=0.0)
    return float(np.abs(clean).max() + 4.0 * worst)


def seeds(seed: int, n: int) -> list[int]:
    """n independent batch seeds from one study seed."""
    return [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(n)]
