"""`multipath`: the window fitted with K echoes, the earliest strong one is the first arrival.

Echoes are added greedily on the dechirped residual while each removes at least `noise_gain`
noise variances (read out of band, snr.py), then a joint variable-projection least-squares fit
moves all delays; the earliest echo whose amplitude is at least `first_path_fraction` of the
strongest is taken, then its carrier phase. The reflections that overlap the direct path's
0.45 m lobe are modelled instead of biasing it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial

import numpy as np

from labapp.ranging.compression import PulseCompressor
from labapp.ranging.dechirp import (
    DEFAULT_NFFT,
    cached_dechirper,
    check_nfft,
    finish_lag,
    lobe_top,
)
from labapp.ranging.fits import FitCache
from labapp.ranging.params import check_range, check_whole
from labapp.ranging.snr import noise_variance

_MERGE_LAGS = 5.0  # echoes fitted closer than this (9 mm) are one echo
_BOUND_LAGS = 60.0  # the joint fit may move a greedy echo 0.1 m (overlapping lobes bias it)
_MIN_GAIN = 2e-3  # an echo must explain 0.2 % of the window's energy (-27 dB) to be fitted
MAX_EVALUATIONS = 30  # joint-fit evaluations (each: one K-echo projection and Jacobian)


@dataclass(frozen=True)
class MultipathParams:
    paths: int = 8
    first_path_fraction: float = 0.3
    noise_gain: float = 20.0  # an echo must remove this many noise variances (noise: ~3)
    nfft: int = DEFAULT_NFFT
    carrier_phase: bool = True
    phase_offset_rad: float = 0.0

    def __post_init__(self) -> None:
        check_whole("multipath.paths", self.paths, 1, 32, "echoes")
        check_range("multipath.first_path_fraction", self.first_path_fraction, 1e-6, 1.0,
                    "it must be a fraction of the strongest echo, above 0 and at most 1")
        check_range("multipath.noise_gain", self.noise_gain, 0.0, 1e4,
                    "it must be a number of noise variances from 0 to 10000")
        check_nfft("multipath", self.nfft)
        check_range("multipath.phase_offset_rad", self.phase_offset_rad, -np.pi, np.pi,
                    "it must be an angle from -pi to pi")

    @property
    def fit_key(self) -> tuple[int, int, float]:
        """What the echo fit depends on (first_path_fraction and the phase step do not)."""
        return (self.paths, self.nfft, self.noise_gain)


def _design(comp: PulseCompressor, lags: np.ndarray) -> np.ndarray:
    """Columns Re u and -Im u per echo: window = design @ [Re c; Im c]."""
    u = comp.segment(lags)
    return np.concatenate([u.real, -u.imag]).T


def _fit(comp: PulseCompressor, window: np.ndarray, lags: np.ndarray
         ) -> tuple[np.ndarray, np.ndarray]:
    """Complex echo amplitudes at these lags and the residual (least squares)."""
    design = _design(comp, lags)
    coef = np.linalg.lstsq(design, window, rcond=None)[0]
    k = lags.size
    return coef[:k] + 1j * coef[k:], window - design @ coef


class _Projection:
    """Variable projection: at given delays the echo amplitudes are a linear least-squares
    problem, so only the delays are iterated, on the residual P(lags) window where P projects
    out the echoes' span. Kaufman's Jacobian, -P dPhi/dlag c, costs one more segment instead of
    one fit per delay (a finite-difference Jacobian)."""

    def __init__(self, comp: PulseCompressor, window: np.ndarray) -> None:
        self.comp, self.window = comp, window
        self._key: bytes | None = None

    def residual(self, lags: np.ndarray) -> np.ndarray:
        return self._at(lags)[0]

    def jacobian(self, lags: np.ndarray) -> np.ndarray:
        return self._at(lags)[1]

    def _at(self, lags: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = np.asarray(lags, dtype=float).tobytes()
        if key != self._key:  # least_squares asks for both at the same point
            u, du = self.comp.segment_with_derivative(lags)
            design = np.concatenate([u.real, -u.imag]).T
            basis, singular, vh = np.linalg.svd(design, full_matrices=False)
            # lstsq's default cut-off for a rank-deficient design (coinciding echoes)
            keep = singular > singular[0] * np.finfo(float).eps * max(design.shape)
            basis, singular, vh = basis[:, keep], singular[keep], vh[keep]
            inner = basis.T @ self.window
            coef = vh.T @ (inner / singular)
            k = lags.size
            moved = ((coef[:k] + 1j * coef[k:])[:, None] * du).real.T  # dPhi/dlag_k c_k
            self._key = key
            self._value = (self.window - basis @ inner,
                           -(moved - basis @ (basis.T @ moved)))
        return self._value


def fit_echoes(comp: PulseCompressor, window: np.ndarray, paths: int, nfft: int,
               noise_gain: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Delays (fractional lags, sorted) and complex amplitudes of up to `paths` echoes."""
    from scipy.optimize import least_squares  # 0.3 s to import: not at the registry's load

    dc = cached_dechirper(comp, nfft)
    lags: list[float] = []
    residual = window
    energy = float(window @ window)
    # an echo fitted to pure noise removes about 3 sigma^2 (three parameters): ask for more
    floor = max(_MIN_GAIN * energy, noise_gain * float(noise_variance(comp, window)[0]))
    for _ in range(paths):
        top = float(dc.lags[np.argmax(dc.envelope(residual))])
        candidate = [*lags, lobe_top(comp, residual, top, dc.lag_step)]
        trial = _fit(comp, window, np.array(candidate))[1]
        if lags and float(residual @ residual - trial @ trial) < floor:
            break  # the next echo would explain nothing real: stop before fitting noise
        lags, residual = candidate, trial
    start = np.array(lags)
    projection = _Projection(comp, window)
    joint = least_squares(projection.residual, start, jac=projection.jacobian,
                          bounds=(start - _BOUND_LAGS, start + _BOUND_LAGS),
                          max_nfev=MAX_EVALUATIONS, xtol=1e-6, ftol=1e-6)
    fitted = np.sort(joint.x)
    fitted = fitted[np.concatenate(([True], np.diff(fitted) > _MERGE_LAGS))]
    return fitted, _fit(comp, window, fitted)[0]


def locate_multipath(windows: np.ndarray, comp: PulseCompressor,
                     sets: Sequence[MultipathParams], fits: FitCache | None = None
                     ) -> np.ndarray:
    """Fractional lags (n_sets, n), NaN for an all-zero window. Echo fits go through `fits`
    (one per call if none is given): sets with the same fit_key share one."""
    fits = FitCache() if fits is None else fits
    out = np.full((len(sets), windows.shape[0]), np.nan)
    for i, window in enumerate(windows):
        if not np.any(window):
            continue
        for j, p in enumerate(sets):
            lags, amplitudes = fits.get("echoes", window, p.fit_key, partial(
                fit_echoes, comp, window, p.paths, p.nfft, p.noise_gain))
            strong = np.abs(amplitudes) >= p.first_path_fraction * np.abs(amplitudes).max()
            first = int(np.argmax(strong))
            out[j, i] = finish_lag(comp, window, float(lags[first]), complex(amplitudes[first]),
                                   p.carrier_phase, p.phase_offset_rad)
    return out
