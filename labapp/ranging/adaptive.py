"""`adaptive`: `dechirp-pencil` above an out-of-band SNR estimate, `multipath` below it.

The pencil resolves close echoes best but breaks up in noise; the multipath fit is the more
robust there. Its fits go through the batch's FitCache, so run beside `dechirp-pencil` and
`multipath` (a replay of every estimator) it costs no fit of its own.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from labapp.ranging.compression import PulseCompressor
from labapp.ranging.fits import FitCache
from labapp.ranging.multipath import MultipathParams, locate_multipath
from labapp.ranging.params import check_range
from labapp.ranging.pencil import PencilParams, locate_pencil
from labapp.ranging.snr import window_snr_db


@dataclass(frozen=True)
class AdaptiveParams:
    switch_snr_db: float = 14.0

    def __post_init__(self) -> None:
        check_range("adaptive.switch_snr_db", self.switch_snr_db, -20.0, 80.0,
                    "it must be a window SNR in dB from -20 to 80")


def locate_adaptive(windows: np.ndarray, comp: PulseCompressor,
                    sets: Sequence[AdaptiveParams], fits: FitCache | None = None) -> np.ndarray:
    """dechirp-pencil where the window's estimated SNR is at least switch_snr_db, the
    multipath fit below it, each with its default parameters."""
    fits = FitCache() if fits is None else fits
    snr = window_snr_db(comp, windows)
    out = np.full((len(sets), windows.shape[0]), np.nan)
    for j, p in enumerate(sets):
        high = snr >= p.switch_snr_db
        if high.any():
            out[j, high] = locate_pencil(windows[high], comp, [PencilParams()], fits)[0]
        if (~high).any():
            out[j, ~high] = locate_multipath(windows[~high], comp, [MultipathParams()], fits)[0]
    return out
