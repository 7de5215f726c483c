"""Run estimators over windows: one compression shared by all of them."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from labapp.ranging.compression import PulseCompressor
from labapp.ranging.estimators import EstimatorRun, default_runs
from labapp.ranging.refine import refine_index

CHUNK = 32  # windows compressed together: large enough to amortise calls, small enough for cache


def estimate_distances(comp: PulseCompressor, windows: np.ndarray,
                       runs: Sequence[EstimatorRun] | None = None,
                       refine: bool = False) -> dict[str, np.ndarray]:
    """Distance estimates (metres, NaN where an estimator found nothing) per run label.

    windows is (n_rx,) or (n, n_rx); the result arrays have one entry per window. refine=False
    is the paper's integer-lag pick; refine=True interpolates the picked lobe (see refine.py).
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
    if refine:
        analytic = comp.correlate_analytic(w)
        magnitude, envelope = np.abs(analytic.real), np.abs(analytic)
    else:
        magnitude = np.abs(comp.correlate(w))
    picks = _pick_grouped(magnitude, comp, runs)
    positions = np.where(picks >= 0, picks, np.nan)
    if refine:
        for k, i in zip(*np.nonzero(picks >= 0), strict=True):
            positions[k, i] = refine_index(comp, w[i], envelope[i], int(picks[k, i]))
    return positions


def _pick_grouped(magnitude: np.ndarray, comp: PulseCompressor,
                  runs: Sequence[EstimatorRun]) -> np.ndarray:
    """Picks (n_runs, n) for every run, calling each estimator once with all its parameter sets."""
    groups: dict[str, list[int]] = {}
    for k, run in enumerate(runs):
        groups.setdefault(run.estimator.id, []).append(k)
    picks = np.empty((len(runs), magnitude.shape[0]), dtype=int)
    for members in groups.values():
        estimator = runs[members[0]].estimator
        picks[members] = estimator.pick(magnitude, comp, [runs[k].params for k in members])
    return picks
