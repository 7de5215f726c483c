"""Fusion of the repeated windows of one point into one distance estimate.

Coherent: every window is put on the first window's sample clock (its trigger may have
fired up to a sample earlier or later: the shift is the least-squares fit of the window's
quintic interpolating spline to the first window, scipy's make_interp_spline and
minimize_scalar), the aligned windows are averaged sample by sample (only where a window
reaches without extrapolation), and the estimator runs on that mean window. The noise
falls by the number of windows, so the crest choice sees about 4.8 dB more SNR with three.
The mean window is on the first window's clock; referring its distance to the mean of the
windows' clocks (offset_lags) averages their trigger jitter as well.

Non-coherent fallback: the median of the per-window estimates, used for a point when any of
its windows does not match the first within its noise: a mean squared residual after
alignment above COHERENCE_RATIO times twice the lower of the two windows' noise variances
(read out of band, snr.noise_variance; the lower, as a burst raises its own window's) plus
RESIDUAL_FLOOR of the window's power (the interpolation's own error), or a shift at the
search bound (the microphone moved by more than 2.6 mm, a burst, a window of another point).
Matching windows of the paper's room stayed below 2 at 3 to 20 dB (600 pairs each); a
16-sample burst at the window's peak level, a move of 1 cm or another point's window gave 4.8
and more, or hit the bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from labapp.ranging.compression import PulseCompressor
from labapp.ranging.snr import noise_variance

MAX_SHIFT_SAMPLES = 1.5  # search bound: the jitter allowed between windows (1) and a margin
COHERENCE_RATIO = 3.0  # residual / (2 x the lower noise variance): above it, not coherent
RESIDUAL_FLOOR = 1e-4  # -40 dB of the window's power: far above the spline's own error
_EDGE = 2  # samples at each end left out of the fit (reached by every shift up to 2)
_SPLINE_ORDER = 5  # 2e-4 RMS relative error at 4.4 samples per carrier period (tested)


@dataclass(frozen=True)
class Fused:
    """The fusion of the first k windows of a point."""

    window: np.ndarray  # their mean, on the first window's clock
    offset_lags: float  # lags to add to a distance from `window`: the windows' mean clock
    coherent: bool  # False: use the median of the per-window estimates (fallback)
    windows: int

    def distance_m(self, fused_m: float, window_m: np.ndarray, comp: PulseCompressor
                   ) -> float:
        """The point's estimate: the fused window's distance referred to the windows' mean
        clock when coherent, else the median of the per-window distances (NaN ignored)."""
        if self.coherent:
            return fused_m + self.offset_lags * comp.sound_speed_mps / comp.fs_hz
        finite = np.asarray(window_m, dtype=float)[:self.windows]
        finite = finite[np.isfinite(finite)]
        return float(np.median(finite)) if finite.size else math.nan


@dataclass(frozen=True)
class Alignment:
    """A point's windows on the first one's clock."""

    aligned: np.ndarray  # (K, n): window k resampled on window 0's clock, NaN where unreached
    shifts: np.ndarray  # (K,) samples by which window k's trigger followed window 0's
    agrees: np.ndarray  # (K,) window k matches window 0 within its noise (True for window 0)

    def fused(self, k: int | None = None) -> Fused:
        """The fusion of the first k windows (all by default)."""
        k = self.aligned.shape[0] if k is None else k
        if not 1 <= k <= self.aligned.shape[0]:
            raise ValueError(f"k = {k!r} is not allowed: this point has "
                             f"{self.aligned.shape[0]} windows.")
        window = np.nanmean(self.aligned[:k], axis=0)  # window 0 reaches every sample
        return Fused(window, -float(np.mean(self.shifts[:k])), bool(np.all(self.agrees[:k])),
                     k)


def align(comp: PulseCompressor, windows: np.ndarray) -> Alignment:
    """Align windows (K, n_rx) of one point to the first (see the module's docstring)."""
    from scipy.interpolate import BSpline, make_interp_spline  # on first use

    w = np.atleast_2d(np.asarray(windows, dtype=float))
    n = np.arange(w.shape[1])
    noise = noise_variance(comp, w)
    power = float(np.mean(w[0] ** 2))
    aligned, shifts, agrees = [w[0]], [0.0], [True]
    # every window's spline in one solve (they share the knots); each is then a view of it
    splines = make_interp_spline(n, w[1:].T, k=_SPLINE_ORDER) if len(w) > 1 else None
    for k in range(1, w.shape[0]):
        assert splines is not None
        spline = BSpline.construct_fast(splines.t, splines.c[:, k - 1], splines.k)
        shift, residual = _fit_shift(spline, w[0], n)
        agrees.append(bool(abs(shift) < MAX_SHIFT_SAMPLES - 1e-3 and residual <= (
            COHERENCE_RATIO * 2.0 * min(noise[0], noise[k]) + RESIDUAL_FLOOR * power)))
        at = n - shift  # window k's fractional index of window 0's sample n
        reached = (at >= 0) & (at <= n[-1])
        aligned.append(np.where(reached, spline(np.clip(at, 0, n[-1])), np.nan))
        shifts.append(shift)
    return Alignment(np.array(aligned), np.array(shifts), np.array(agrees))


def _fit_shift(spline: object, reference: np.ndarray, n: np.ndarray) -> tuple[float, float]:
    """The shift e minimising the mean of (spline(n - e) - reference)^2 over the inner
    samples (every |e| <= _EDGE reaches them), with that mean: Brent's bounded method, the
    cost being one smooth lobe within +-MAX_SHIFT_SAMPLES (a carrier half-period is 2.2 to
    3.9 samples)."""
    from scipy.optimize import minimize_scalar

    inner = n[_EDGE:-_EDGE]
    target = reference[_EDGE:-_EDGE]

    def cost(e: float) -> float:
        d = spline(inner - e) - target  # type: ignore[operator]
        return float(np.mean(d * d))

    best = minimize_scalar(cost, bounds=(-MAX_SHIFT_SAMPLES, MAX_SHIFT_SAMPLES),
                           method="bounded", options={"xatol": 1e-5})
    return float(best.x), float(best.fun)
