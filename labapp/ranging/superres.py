"""Estimators beyond the paper: they locate the first arrival to a fraction of a sample.

Each takes the raw windows (not |R|) and returns fractional lags, NaN where it found nothing:

- `dechirp-phase`: the envelope by stretch processing (dechirp.py), the first envelope peak at
  least `first_peak_fraction` of the highest (a leading-edge rule: on the smooth envelope an
  overlapping reflection steals the direct peak's prominence, not its height), the exact lobe
  top, then the carrier phase. About 5 % of the paper's correlation cost.
- `multipath`: fits the window with K echoes (greedy on the dechirped residual, then a joint
  variable-projection least-squares fit of all delays), takes the earliest echo whose
  amplitude is at least `first_path_fraction` of the strongest, then its carrier phase. Echoes
  are added while each removes at least `noise_gain` noise variances (read out of band). The
  reflections that overlap the direct path's 0.45 m lobe are modelled instead of biasing it.
- `dechirp-pencil`: a forward-backward matrix pencil on the dechirped window (each path one
  exponential), the earliest component at least `first_path_fraction` of the strongest, then
  its carrier phase. It separates echoes closer than the lobe, but breaks up in noise.
- `adaptive`: `dechirp-pencil` above an out-of-band SNR estimate, `multipath` below it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any, TypeVar

import numpy as np
import scipy.fft
from scipy.linalg import eigh
from scipy.optimize import least_squares
from scipy.signal import find_peaks, firwin

from labapp.acoustics.transducers import group_delay_s
from labapp.config import ConfigError
from labapp.ranging.compression import PulseCompressor
from labapp.ranging.dechirp import (
    DEFAULT_NFFT,
    Dechirper,
    carrier_phase_lag,
    dechirp_reference,
    lobe_top,
)
from labapp.ranging.params import check_range, check_whole, paper_samples_m

T = TypeVar("T")
_MERGE_LAGS = 5.0  # echoes fitted closer than this (9 mm) are one echo
_BOUND_LAGS = 60.0  # the joint fit may move a greedy echo 0.1 m (overlapping lobes bias it)
_MIN_GAIN = 2e-3  # an echo must explain 0.2 % of the window's energy (-27 dB) to be fitted
MAX_EVALUATIONS = 30  # joint-fit evaluations (each: one K-echo projection and Jacobian)


_MEMO_SIZE = 4096  # windows whose fits are remembered per compressor


def _memo(comp: PulseCompressor, name: str, window: np.ndarray, key: object,
          compute: Callable[[], T]) -> T:
    """A fit of this very window computed once: `adaptive` reuses the pencil and multipath
    results when they run in the same replay (they are pure functions of the window)."""
    memo: dict[tuple[bytes, object], Any] = comp.cached(("memo", name), dict)
    full_key = (window.tobytes(), key)
    if full_key not in memo:
        if len(memo) >= _MEMO_SIZE:
            memo.clear()
        memo[full_key] = compute()
    return memo[full_key]


def _dechirper(comp: PulseCompressor, nfft: int) -> Dechirper:
    return comp.cached(("dechirper", nfft), lambda: Dechirper(comp, nfft))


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
        amplitude = complex(comp.complex_amplitude(window, np.array([lag]))[0])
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
    dc = _dechirper(comp, nfft)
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
                     sets: Sequence[MultipathParams]) -> np.ndarray:
    out = np.full((len(sets), windows.shape[0]), np.nan)
    for i, window in enumerate(windows):
        if not np.any(window):
            continue
        for j, p in enumerate(sets):
            lags, amplitudes = _memo(
                comp, "echoes", window, (p.paths, p.nfft, p.noise_gain),
                partial(fit_echoes, comp, window, p.paths, p.nfft, p.noise_gain))
            strong = np.abs(amplitudes) >= p.first_path_fraction * np.abs(amplitudes).max()
            first = int(np.argmax(strong))
            out[j, i] = _finish(comp, window, float(lags[first]), complex(amplitudes[first]),
                                p.carrier_phase, p.phase_offset_rad)
    return out


@dataclass(frozen=True)
class PencilParams:
    order: int = 10
    pencil_fraction: float = 0.5
    first_path_fraction: float = 0.3
    taps: int = 11
    carrier_phase: bool = True
    phase_offset_rad: float = 0.0

    def __post_init__(self) -> None:
        check_whole("dechirp-pencil.order", self.order, 1, 40, "exponentials")
        check_range("dechirp-pencil.pencil_fraction", self.pencil_fraction, 0.1, 0.9,
                    "it must be a fraction of the dechirped samples from 0.1 to 0.9")
        check_range("dechirp-pencil.first_path_fraction", self.first_path_fraction, 1e-6, 1.0,
                    "it must be a fraction of the strongest component, above 0 and at most 1")
        if not (isinstance(self.taps, int) and 3 <= self.taps <= 63 and self.taps % 2):
            raise ConfigError(f"dechirp-pencil.taps = {self.taps!r} is not allowed: it must be "
                              "an odd whole number from 3 to 63.")
        check_range("dechirp-pencil.phase_offset_rad", self.phase_offset_rad, -np.pi, np.pi,
                    "it must be an angle from -pi to pi")


_PENCIL_MERGE_LAGS = 20.0  # poles closer than this (3.5 cm) are one echo split by the pencil
_PENCIL_RANK_DB = 40.0  # singular values this far under the largest are rounding, not echoes


class Pencil:
    """Dechirped window -> complex band-pass (drops the negative-frequency image) -> forward-
    backward matrix pencil: every path is one undamped exponential whose frequency is the
    chirp rate times its delay, so close paths are separated below the 0.45 m lobe width."""

    def __init__(self, comp: PulseCompressor, taps: int) -> None:
        self.comp = comp
        rate = comp.chirp.rate_hz_per_s
        self.conjugate = dechirp_reference(comp)
        # pass the tones of every delay the window can hear, stop the image near -2 f
        nu_lo, nu_hi = sorted(-rate * comp.lags[[0, -1]] / comp.fs_hz)
        centre, half = 0.5 * (nu_lo + nu_hi), 0.5 * (nu_hi - nu_lo) + 2e3
        self.band = firwin(taps, half, fs=comp.fs_hz) * np.exp(
            2j * np.pi * centre * np.arange(taps) / comp.fs_hz)
        self.front_end_lags = _group_delay_lags(comp)

    def components(self, window: np.ndarray, order: int, fraction: float
                   ) -> tuple[np.ndarray, np.ndarray]:
        """Delays (lags, front-end group delay removed) and |amplitudes| of the echoes heard,
        split components merged (see _clusters)."""
        _, poles, amplitude = self._pencil(window, order, fraction)
        lags = self._lags(poles)
        audible = np.flatnonzero(self._audible(lags, poles))
        clusters = [audible[c] for c in _clusters(lags[audible], amplitude[audible])]
        return (np.array([lags[c[0]] for c in clusters]),
                np.array([amplitude[c[0]] for c in clusters]))

    def first_path(self, window: np.ndarray, p: PencilParams) -> float:
        """The earliest echo at least first_path_fraction of the strongest (NaN if none)."""
        lags, amplitude = self.components(window, p.order, p.pencil_fraction)
        if not lags.size:
            return math.nan
        return float(lags[np.argmax(amplitude >= p.first_path_fraction * amplitude.max())])

    def _pencil(self, window: np.ndarray, order: int, fraction: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        z = np.convolve(window * self.conjugate, self.band, mode="valid")
        n = z.size
        width = round(n * fraction)
        hankel = np.lib.stride_tricks.sliding_window_view(z, width + 1)
        hankel = np.concatenate([hankel, np.conj(hankel[::-1, ::-1])])
        # the signal subspace: the top right singular vectors of the Hankel matrix, as the
        # top eigenvectors of its Gram matrix (the same to rounding, a fraction of an SVD)
        top = min(order, width + 1)
        power, vectors = eigh(hankel.conj().T @ hankel, subset_by_index=[width + 1 - top, width],
                              driver="evx")
        # no more exponentials than the numerical rank: a lone clean echo is one pole
        keep = max(1, int(np.sum(power > power[-1] * 10 ** (-_PENCIL_RANK_DB / 10))))
        rows = vectors[:, ::-1][:, :keep].conj().T
        poles = np.linalg.eigvals(rows[:, 1:] @ np.linalg.pinv(rows[:, :-1]))
        vandermonde = poles[None, :] ** np.arange(n)[:, None]
        amplitude = np.abs(np.linalg.lstsq(vandermonde, z, rcond=None)[0])
        return z, poles, amplitude

    def _lags(self, poles: np.ndarray) -> np.ndarray:
        comp = self.comp
        lags = -np.angle(poles) * comp.fs_hz ** 2 / (2 * np.pi * comp.chirp.rate_hz_per_s)
        return lags - np.interp(lags, comp.lags, self.front_end_lags)

    def _audible(self, lags: np.ndarray, poles: np.ndarray) -> np.ndarray:
        return ((lags > self.comp.lags[0]) & (lags < self.comp.lags[-1])
                & (np.abs(np.abs(poles) - 1.0) < 0.1))


def _clusters(lags: np.ndarray, amplitude: np.ndarray) -> list[np.ndarray]:
    """Indices of components closer than _PENCIL_MERGE_LAGS (one echo split by the pencil),
    in order of delay, each cluster's strongest first."""
    order = np.argsort(lags)
    gaps = np.flatnonzero(np.diff(lags[order]) > _PENCIL_MERGE_LAGS) + 1
    return [c[np.argsort(-amplitude[c])] for c in np.split(order, gaps)]


def _pencil(comp: PulseCompressor, taps: int) -> Pencil:
    return comp.cached(("pencil", taps), lambda: Pencil(comp, taps))


def _group_delay_lags(comp: PulseCompressor) -> np.ndarray:
    """The front end's group delay (lags) at each lag's mid-window frequency (0 without one)."""
    if comp.front_end is None:
        return np.zeros(comp.lags.size)
    t = comp.wake_delay_s + (0.5 * (comp.n_rx - 1) - comp.lags) / comp.fs_hz
    f = np.clip(comp.chirp.instantaneous_frequency_hz(t), 1.0, None)
    return group_delay_s(comp.front_end, f) * comp.fs_hz


def locate_pencil(windows: np.ndarray, comp: PulseCompressor,
                  sets: Sequence[PencilParams]) -> np.ndarray:
    out = np.full((len(sets), windows.shape[0]), np.nan)
    for j, p in enumerate(sets):
        pencil = _pencil(comp, p.taps)
        for i, window in enumerate(windows):
            if not np.any(window):
                continue
            lag = _memo(comp, "pencil", window, p, partial(pencil.first_path, window, p))
            if math.isfinite(lag):
                out[j, i] = _finish(comp, window, lag, None, p.carrier_phase,
                                    p.phase_offset_rad)
    return out


_BAND_MARGIN_HZ = 5e3  # out-of-band noise is read this far from the chirp's band


def window_snr_db(comp: PulseCompressor, windows: np.ndarray) -> np.ndarray:
    """The window SNR estimated from its out-of-band spectrum (see noise_variance)."""
    w = np.atleast_2d(np.asarray(windows, dtype=float))
    noise = noise_variance(comp, w)
    power = np.mean(w * w, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return 10 * np.log10(np.maximum(power - noise, 0.0) / noise)


def noise_variance(comp: PulseCompressor, windows: np.ndarray) -> np.ndarray:
    """Per-sample noise variance of each window, read outside the chirp's band.

    Assumes white noise at the ADC (as simulated; amplifier noise after an analog band-pass
    would be under-read). A Hann-windowed FFT keeps the echoes' leakage 80 dB down 15 kHz from
    the band, so the bins outside it hold noise only.
    """
    w = np.atleast_2d(np.asarray(windows, dtype=float))
    taper = np.hanning(comp.n_rx)
    spectrum = np.abs(scipy.fft.rfft(w * taper, axis=-1)) ** 2
    f = scipy.fft.rfftfreq(comp.n_rx, 1.0 / comp.fs_hz)
    lo = min(comp.chirp.f_start_hz, comp.chirp.f_stop_hz) - _BAND_MARGIN_HZ
    hi = max(comp.chirp.f_start_hz, comp.chirp.f_stop_hz) + _BAND_MARGIN_HZ
    outside = ((f > 0) & (f < lo)) | ((f > hi) & (f < f[-1]))
    return spectrum[:, outside].mean(axis=1) / np.sum(taper ** 2)


@dataclass(frozen=True)
class AdaptiveParams:
    switch_snr_db: float = 14.0

    def __post_init__(self) -> None:
        check_range("adaptive.switch_snr_db", self.switch_snr_db, -20.0, 80.0,
                    "it must be a window SNR in dB from -20 to 80")


def locate_adaptive(windows: np.ndarray, comp: PulseCompressor,
                    sets: Sequence[AdaptiveParams]) -> np.ndarray:
    """dechirp-pencil where the window's estimated SNR is at least switch_snr_db (it resolves
    close echoes best but breaks up in noise), the multipath fit below it."""
    snr = window_snr_db(comp, windows)
    out = np.full((len(sets), windows.shape[0]), np.nan)
    for j, p in enumerate(sets):
        high = snr >= p.switch_snr_db
        if high.any():
            out[j, high] = locate_pencil(windows[high], comp, [PencilParams()])[0]
        if (~high).any():
            out[j, ~high] = locate_multipath(windows[~high], comp, [MultipathParams()])[0]
    return out
