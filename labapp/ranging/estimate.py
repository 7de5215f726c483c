"""Run estimators over windows: one compression shared by all of them."""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import nullcontext
from functools import cache

import numpy as np
from threadpoolctl import ThreadpoolController

from labapp.ranging.compression import PulseCompressor
from labapp.ranging.estimators import EstimatorRun, Profiles, default_runs
from labapp.ranging.fits import FitCache
from labapp.ranging.refine import refine_index

CHUNK = 32  # windows compressed together: large enough to amortise calls, small enough for cache


@cache
def _blas() -> ThreadpoolController:
    """The BLAS libraries the locators use, scipy's LAPACK among them: the controller sees
    only libraries already loaded, and scipy.linalg is otherwise imported on first use (an
    unlimited scipy BLAS in each of two workers makes them slower than one process)."""
    import scipy.linalg  # noqa: F401

    return ThreadpoolController()


def estimate_distances(comp: PulseCompressor, windows: np.ndarray,
                       runs: Sequence[EstimatorRun] | None = None,
                       refine: bool = False) -> dict[str, np.ndarray]:
    """Distance estimates (metres, NaN where an estimator found nothing) per run label.

    windows is (n_rx,) or (n, n_rx); the result arrays have one entry per window. refine=False
    is the paper's integer-lag pick; refine=True interpolates the picked lobe (see refine.py).
    Window locators (the estimators beyond the paper) always return fractional lags; the fits
    they share (see fits.py) are shared within each batch of CHUNK windows and then dropped.
    """
    runs = default_runs() if runs is None else runs
    w = np.atleast_2d(np.asarray(windows, dtype=float))
    positions = np.concatenate(
        [_positions(comp, w[i:i + CHUNK], runs, refine) for i in range(0, w.shape[0], CHUNK)],
        axis=1,
    ) if w.shape[0] else np.empty((len(runs), 0))
    distances = (comp.lags[0] + positions) * (comp.sound_speed_mps / comp.fs_hz)
    return {run.label: distances[k] for k, run in enumerate(runs)}


def _positions(comp: PulseCompressor, w: np.ndarray, runs: Sequence[EstimatorRun],
               refine: bool) -> np.ndarray:
    """Fractional profile index per run and window (NaN where nothing was found)."""
    positions = np.full((len(runs), w.shape[0]), np.nan)
    groups: dict[str, list[int]] = {}
    for k, run in enumerate(runs):
        groups.setdefault(run.estimator.id, []).append(k)
    pickers = [m for m in groups.values() if runs[m[0]].estimator.locate is None]
    fits = FitCache()  # these windows' fits, shared by the locators below (adaptive's)
    locators = [m for m in groups.values() if runs[m[0]].estimator.locate is not None]
    # the locators' matrices are small (at most 196 x 94): BLAS threads only cost them time
    with _blas().limit(limits=1, user_api="blas") if locators else nullcontext():
        for members in locators:
            locate = runs[members[0]].estimator.locate
            assert locate is not None
            params = [runs[k].params for k in members]
            positions[members] = locate(w, comp, params, fits) - comp.lags[0]
    if not pickers:
        return positions
    if refine:
        analytic = comp.correlate_analytic(w)
        magnitude, envelope = np.abs(analytic.real), np.abs(analytic)
    else:
        magnitude = np.abs(comp.correlate(w))
    profiles = Profiles(magnitude)  # shared by the pickers below
    for members in pickers:
        pick = runs[members[0]].estimator.pick
        assert pick is not None  # every estimator without a locator is a profile picker
        picks = pick(profiles, comp, [runs[k].params for k in members])
        for row, k in enumerate(members):
            found = picks[row] >= 0
            positions[k, found] = picks[row, found]
            if refine:
                for i in np.flatnonzero(found):
                    positions[k, i] = refine_index(comp, w[i], envelope[i], int(picks[row, i]))
    return positions
