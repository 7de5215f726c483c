"""Estimators beyond the paper: they locate the first arrival to a fraction of a sample.

Each takes the raw windows (not |R|) and returns fractional lags, NaN where it found nothing:

- `dechirp-phase`: the envelope by stretch processing (dechirp.py), the first envelope peak at
  least `first_peak_fraction` of the highest (a leading-edge rule: on the smooth envelope an
  overlapping reflection steals the direct peak's prominence, not its height), the exact lobe
  top, then the carrier phase. About 5 % of the paper's correlation cost.
- `multipath`: fits the window with K echoes (greedy on the dechirped residual, then a joint
  variable-projection least-squares fit of all delays), takes the earliest echo whose
  amplitude is at least `first_path_fraction` of the strongest, then its carrier phase. The
  reflections that overlap the direct path's 0.45 m lobe are modelled instead of biasing it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import find_peaks

from labapp.config import ConfigError
from labapp.ranging.compression import PulseCompressor
from labapp.ranging.dechirp import DEFAULT_NFFT, Dechirper, carrier_phase_lag, lobe_top
from labapp.ranging.params import check_range, paper_samples_m

_MERGE_LAGS = 5.0  # echoes fitted closer than this (9 mm) are one echo
_BOUND_LAGS = 60.0  # the joint fit may move a greedy echo 0.1 m (overlapping lobes bias it)
_MIN_GAIN = 2e-3  # an echo must explain 0.2 % of the window's energy (-27 dB) to be fitted
MAX_EVALUATIONS = 30  # joint-fit evaluations (each: K + 1 small least-squares problems)


def _dechirper(comp: PulseCompressor, nfft: int) -> Dechirper:
    return comp.cached(("dechirper", nfft), lambda: Dechirper(comp, nfft))  # type: ignore[arg-type,return-value]


@dataclass(frozen=True)
class DechirpPhaseParams:
    first_peak_fraction: float = 0.5
    min_peak_distance_m: float = paper_samples_m(300)
    nfft: int = DEFAULT_NFFT
    carrier_phase: bool = True
    phase_offset_rad: float = 0.0

    def __post_init__(self) -> None:
        check_range("dechirp-phase.first_peak_fraction", self.first_peak_fraction, 1e-9, 1.0,
                    "it must be a fraction of the highest peak, above 0 and at most 1")
        check_range("dechirp-phase.min_peak_distance_m", self.min_peak_distance_m, 1e-6, 100,
                    "it must be a positive distance in metres")
        _check_nfft("dechirp-phase", self.nfft)
        check_range("dechirp-phase.phase_offset_rad", self.phase_offset_rad, -np.pi, np.pi,
                    "it must be an angle from -pi to pi")


@dataclass(frozen=True)
class MultipathParams:
    paths: int = 6
    first_path_fraction: float = 0.5
    nfft: int = DEFAULT_NFFT
    carrier_phase: bool = True
    phase_offset_rad: float = 0.0

    def __post_init__(self) -> None:
        if not (isinstance(self.paths, int) and 1 <= self.paths <= 32):
            raise ConfigError(f"multipath.paths = {self.paths!r} is not allowed: it must be a "
                              "whole number of echoes from 1 to 32.")
        check_range("multipath.first_path_fraction", self.first_path_fraction, 1e-6, 1.0,
                    "it must be a fraction of the strongest echo, above 0 and at most 1")
        _check_nfft("multipath", self.nfft)
        check_range("multipath.phase_offset_rad", self.phase_offset_rad, -np.pi, np.pi,
                    "it must be an angle from -pi to pi")


def _check_nfft(name: str, nfft: int) -> None:
    if not (isinstance(nfft, int) and 256 <= nfft <= 65536 and nfft & (nfft - 1) == 0):
        raise ConfigError(f"{name}.nfft = {nfft!r} is not allowed: it must be a power of two "
                          "from 256 to 65536.")


def _finish(comp: PulseCompressor, window: np.ndarray, lag: float, amplitude: complex | None,
            carrier_phase: bool, phase_offset_rad: float) -> float:
    """Carrier-phase step on a located echo (its amplitude re-measured if not given)."""
    if not carrier_phase:
        return lag
    if amplitude is None:
        amplitude = complex(comp.complex_amplitude(window, [lag])[0])
    return carrier_phase_lag(comp, lag, amplitude, phase_offset_rad)


def locate_dechirp_phase(windows: np.ndarray, comp: PulseCompressor,
                         sets: Sequence[DechirpPhaseParams]) -> np.ndarray:
    out = np.full((len(sets), windows.shape[0]), np.nan)
    for j, p in enumerate(sets):
        dc = _dechirper(comp, p.nfft)
        envelopes = dc.envelope(windows)
        spacing = dc.samples_for_distance(p.min_peak_distance_m)
        for i, env in enumerate(envelopes):
            peaks = find_peaks(env, distance=spacing)[0]
            if not peaks.size:
                continue
            heights = env[peaks]
            first = peaks[np.argmax(heights >= p.first_peak_fraction * heights.max())]
            lag = lobe_top(comp, windows[i], float(dc.lags[first]), dc.lag_step)
            out[j, i] = _finish(comp, windows[i], lag, None, p.carrier_phase,
                                p.phase_offset_rad)
    return out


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


def fit_echoes(comp: PulseCompressor, window: np.ndarray, paths: int, nfft: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """Delays (fractional lags, sorted) and complex amplitudes of up to `paths` echoes."""
    dc = _dechirper(comp, nfft)
    lags: list[float] = []
    residual = window
    energy = float(window @ window)
    for _ in range(paths):
        top = float(dc.lags[np.argmax(dc.envelope(residual))])
        candidate = [*lags, lobe_top(comp, residual, top, dc.lag_step)]
        trial = _fit(comp, window, np.array(candidate))[1]
        if lags and float(residual @ residual - trial @ trial) < _MIN_GAIN * energy:
            break  # the next echo would explain nothing real: stop before fitting noise
        lags, residual = candidate, trial
    start = np.array(lags)
    bound = _BOUND_LAGS
    joint = least_squares(lambda x: _fit(comp, window, x)[1], start,
                          bounds=(start - bound, start + bound), diff_step=1e-4,
                          max_nfev=MAX_EVALUATIONS)
    fitted = np.sort(joint.x)
    fitted = fitted[np.concatenate(([True], np.diff(fitted) > _MERGE_LAGS))]
    return fitted, _fit(comp, window, fitted)[0]


def locate_multipath(windows: np.ndarray, comp: PulseCompressor,
                     sets: Sequence[MultipathParams]) -> np.ndarray:
    out = np.full((len(sets), windows.shape[0]), np.nan)
    fits: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
    for i, window in enumerate(windows):
        if not np.any(window):
            continue
        for j, p in enumerate(sets):
            key = (p.paths, p.nfft)
            if key not in fits:
                fits[key] = fit_echoes(comp, window, p.paths, p.nfft)
            lags, amplitudes = fits[key]
            strong = np.abs(amplitudes) >= p.first_path_fraction * np.abs(amplitudes).max()
            first = int(np.argmax(strong))
            out[j, i] = _finish(comp, window, float(lags[first]), complex(amplitudes[first]),
                                p.carrier_phase, p.phase_offset_rad)
        fits.clear()
    return out
