"""Fusion of the repeated windows of one point into one distance estimate.

Coherent: every window is put on the first window's sample clock (its trigger may have
fired up to a sample earlier or later: the shift is the least-squares fit of the window's
quintic interpolating spline, scipy's make_interp_spline, to the first window, minimised
exactly as the polynomial it is between whole-sample shifts: _fit_shifts), the aligned
windows are averaged sample by sample (only where a window reaches without extrapolation),
and the estimator runs on that mean window. The noise
falls by the number of windows, so the crest choice sees about 4.8 dB more SNR with three.
The mean window is on the first window's clock; referring its distance to the mean of the
windows' clocks (offset_lags) averages their trigger jitter as well.

Non-coherent fallback: the median of the per-window estimates, used for a point when any of
its windows does not match the first within its noise: a mean squared residual after
alignment above COHERENCE_RATIO times twice the noise variance plus RESIDUAL_FLOOR of the
window's power (the interpolation's own error), or a shift at the search bound (the
microphone moved by more than 2.6 mm, a burst, a window of another point). The noise
variance is the lower of the two windows' readings out of band (snr.noise_variance; the
lower, as a burst raises its own window's), or, with three windows or more, the point's own
in band if that is higher: half the mean square difference of its closest pair of aligned
windows. Band-limited noise (a real front end's) is under-read out of band; the closest
pair measures it where it is, and a single bad window cannot lower it.
Matching windows of the paper's room stayed below 2 at 3 to 20 dB (600 pairs each); a
16-sample burst at the window's peak level, a move of 1 cm or another point's window gave 4.8
and more, or hit the bound.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from labapp.ranging.compression import PulseCompressor
from labapp.ranging.snr import noise_variance

if TYPE_CHECKING:
    from scipy.interpolate import BSpline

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
    if w.shape[0] == 1:
        return Alignment(w.copy(), np.zeros(1), np.ones(1, dtype=bool))
    n = np.arange(w.shape[1])
    noise = noise_variance(comp, w)
    power = float(np.mean(w[0] ** 2))
    # every window's spline in one solve (they share the knots); each is then a view of it
    splines = make_interp_spline(n, w[1:].T, k=_SPLINE_ORDER)
    shifts, residuals = _fit_shifts(splines, w[0])
    aligned = [w[0]]
    for k, shift in enumerate(shifts):
        at = n - shift  # window k + 1's fractional index of window 0's sample n
        reached = (at >= 0) & (at <= n[-1])
        spline = BSpline.construct_fast(splines.t, splines.c[:, k], splines.k)
        aligned.append(np.where(reached, spline(np.clip(at, 0, n[-1])), np.nan))
    aligned_windows = np.array(aligned)
    floor = np.maximum(np.minimum(noise[0], noise[1:]), _in_band_noise(aligned_windows))
    agrees = (np.abs(shifts) < MAX_SHIFT_SAMPLES - 1e-3) & (residuals <= (
        COHERENCE_RATIO * 2.0 * floor + RESIDUAL_FLOOR * power))
    return Alignment(aligned_windows, np.concatenate(([0.0], shifts)),
                     np.concatenate(([True], agrees)))


def _in_band_noise(aligned: np.ndarray) -> float:
    """The noise variance the point's own windows show, in band and out: half the mean
    square difference of its closest pair of aligned windows (0 with fewer than three, where
    the closest pair is the only one and would vouch for itself). A burst or a moved
    microphone raises the pairs it is in, not the closest, so it still fails the test."""
    if aligned.shape[0] < 3:
        return 0.0
    closest = math.inf
    for i, j in itertools.combinations(range(aligned.shape[0]), 2):
        difference = aligned[i] - aligned[j]
        closest = min(closest, 0.5 * float(np.nanmean(difference * difference)))
    return closest


_GRID_PER_SAMPLE = 16  # starting points per sample of shift: well inside one cost lobe
_NEWTON_STEPS = 4  # from there to the minimum's last bits (quadratic convergence)


def _fit_shifts(splines: BSpline, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each window's spline s (a column of `splines`): the shift e, |e| <=
    MAX_SHIFT_SAMPLES, minimising the mean of (s(j - e) - reference[j])^2 over the inner
    samples j (every such e reaches them), and that mean.

    While e stays between two whole samples, each s(j - e) stays on one polynomial piece of
    s (the knots are at whole samples), so the cost is a polynomial in e of degree 2k, built
    from the pieces' Taylor coefficients for all windows at once; on each such span it is
    minimised from the best of a grid by safeguarded Newton steps, and the lowest span wins.
    Brent's bounded method on this cost, one window at a time, finds the same minima to its
    1e-5-sample tolerance (tests/test_fusion.py) at several times the cost.
    """
    k = splines.k
    breaks = np.unique(splines.t)
    taylor = np.stack([splines(breaks[:-1], nu=m) / math.factorial(m) for m in range(k + 1)])
    j = np.arange(_EDGE, reference.size - _EDGE, dtype=float)
    target = reference[_EDGE:reference.size - _EDGE]
    degree = np.arange(k + 1)
    # (a - e)^m = sum over p of binom(m, p) a^(m - p) (-e)^p (binom(m, p) = 0 for p > m)
    signed_binomial = np.array([[math.comb(m, p) * (-1.0) ** p for p in degree]
                                for m in degree])
    # the cost's coefficient of e^q: the Gram entries (p, r) with p + r = q
    to_powers = (degree[:, None] + degree == np.arange(2 * k + 1)[:, None, None]).reshape(
        2 * k + 1, -1).T.astype(float)
    bound = MAX_SHIFT_SAMPLES
    edges = np.unique(np.concatenate(([-bound, bound], np.arange(
        math.ceil(-bound), math.floor(bound) + 1, dtype=float))))
    costs = []
    for lo, hi in itertools.pairwise(edges):
        piece = np.clip(np.searchsorted(breaks, j - 0.5 * (lo + hi), side="right") - 1,
                        0, breaks.size - 2)
        a = j - breaks[piece]  # s(j - e) = sum over m of taylor[m, piece] (a - e)^m
        expand = signed_binomial * a[:, None, None] ** np.maximum(degree[:, None] - degree, 0)
        coef = taylor[:, piece, :].transpose(1, 2, 0)  # (j, windows, m)
        residual = np.matmul(coef, expand)
        residual[:, :, 0] -= target[:, None]  # (j, windows, p): s(j - e) - reference[j]
        residual = residual.transpose(1, 0, 2)  # (windows, j, p): in powers of e
        gram = np.matmul(residual.transpose(0, 2, 1), residual) / j.size
        costs.append(gram.reshape(gram.shape[0], -1) @ to_powers)
    spans, windows = len(edges) - 1, taylor.shape[2]
    shift, value = _polynomial_minima(np.concatenate(costs), np.repeat(edges[:-1], windows),
                                      np.repeat(edges[1:], windows))
    best = np.argmin(value.reshape(spans, -1), axis=0)  # each window's lowest span
    pick = best * windows + np.arange(windows)
    return shift[pick], value[pick]


def _horner(coefficients: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Each polynomial (rows, lowest power first) at its x (one per row, or a row of them)."""
    x = x if x.ndim == 2 else x[:, None]
    value = coefficients[:, -1:] * np.ones_like(x)
    for c in coefficients[:, -2::-1].T:
        value = value * x + c[:, None]
    return value


def _polynomial_minima(coefficients: np.ndarray, lo: np.ndarray, hi: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """The minimum over [lo, hi] of each polynomial (rows of coefficients, lowest power
    first) and where it is: the best of a grid, then Newton steps kept only where they lower
    the value (a bound is a minimum too)."""
    rows = np.arange(len(coefficients))
    points = max(2, math.ceil(float(np.max(hi - lo)) * _GRID_PER_SAMPLE) + 1)
    grid = lo[:, None] + (hi - lo)[:, None] * np.linspace(0.0, 1.0, points)
    values = _horner(coefficients, grid)
    start = np.argmin(values, axis=1)
    x, f = grid[rows, start], values[rows, start]
    powers = np.arange(1, coefficients.shape[1])
    slope = coefficients[:, 1:] * powers
    curvature = slope[:, 1:] * powers[:-1]
    for _ in range(_NEWTON_STEPS):
        g, h = _horner(slope, x)[:, 0], _horner(curvature, x)[:, 0]
        trial = np.clip(x - g / np.where(h > 0, h, np.inf), lo, hi)
        value = _horner(coefficients, trial)[:, 0]
        keep = value <= f
        x, f = np.where(keep, trial, x), np.where(keep, value, f)
    return x, f
