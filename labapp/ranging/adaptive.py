"""`adaptive`: `dechirp-pencil` above an out-of-band SNR estimate, `multipath` below it.

The pencil resolves close echoes best but breaks up in noise; the multipath fit is the more
robust there. Its fits go through the batch's FitCache, so run beside `dechirp-pencil` and
`multipath` (a replay of every estimator) it costs no fit of its own.

A window longer than the 1 ms the pencil's order was tuned on resolves proportionally more
echoes (its delay resolution is 1 / (chirp rate x window)), so adaptive's pencil fits
proportionally more exponentials there (pencil_params): with the tuned 10 at 1.5 ms, the
room's unmodelled echoes pulled the first path's delay 30 to 90 mm late at 2 to 3.5 m from
the speaker, 4 to 8 carrier crests (docs/calibration.md).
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

TUNED_WINDOW_S = 1e-3  # the window PencilParams' default order was tuned on (docs/estimators.md)


@dataclass(frozen=True)
class AdaptiveParams:
    switch_snr_db: float = 14.0

    def __post_init__(self) -> None:
        check_range("adaptive.switch_snr_db", self.switch_snr_db, -20.0, 80.0,
                    "it must be a window SNR in dB from -20 to 80")


def pencil_params(comp: PulseCompressor) -> PencilParams:
    """The pencil adaptive runs: the tuned order for windows up to TUNED_WINDOW_S, scaled
    with the window's duration beyond it (15 at 1.5 ms, 20 at 2 ms), as the number of echoes
    the window resolves grows with it."""
    tuned = PencilParams()
    scale = comp.n_rx / comp.fs_hz / TUNED_WINDOW_S
    return tuned if scale <= 1.0 else PencilParams(order=round(tuned.order * scale))


def locate_adaptive(windows: np.ndarray, comp: PulseCompressor,
                    sets: Sequence[AdaptiveParams], fits: FitCache | None = None) -> np.ndarray:
    """dechirp-pencil where the window's estimated SNR is at least switch_snr_db (its order
    scaled with the window, pencil_params), the multipath fit below it with its defaults."""
    fits = FitCache() if fits is None else fits
    snr = window_snr_db(comp, windows)
    pencil = pencil_params(comp)
    out = np.full((len(sets), windows.shape[0]), np.nan)
    for j, p in enumerate(sets):
        high = snr >= p.switch_snr_db
        if high.any():
            out[j, high] = locate_pencil(windows[high], comp, [pencil], fits)[0]
        if (~high).any():
            out[j, ~high] = locate_multipath(windows[~high], comp, [MultipathParams()], fits)[0]
    return out
