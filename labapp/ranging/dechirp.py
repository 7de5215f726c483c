"""Stretch processing: the correlation envelope from one short FFT, and the carrier-phase step.

Multiplying the window by the conjugate chirp turns every path into a tone whose frequency is
the chirp rate times its delay (docs/reference.md section 1: reflections arrive at other
instantaneous frequencies). For a chirp whose phase is quadratic the identity is exact:

    sum_n y[n] conj(z(t_n - tau)) = const(tau) * DFT{ y[n] conj(z(t_n)) } at nu = -k tau,

so |FFT| of the dechirped window, zero-padded to nfft, is the analytic envelope |R| on a delay
grid of fs / (nfft |k|) (4.9 cm at 2048 points), wherever the window lies inside the chirp,
for about 4 % of the multiply-accumulates of the direct correlation. What it cannot see (the
front end's group delay, the exact lobe top) the refinement below takes from the closed-form
reference (PulseCompressor.segment).

The `dechirp-phase` estimator is that envelope's first peak at least `first_peak_fraction` of
the highest (a leading-edge rule: on the smooth envelope an overlapping reflection steals the
direct peak's prominence, not its height), the exact lobe top, then the carrier phase. About
5 % of the paper's correlation cost. The other estimators beyond the paper (multipath.py,
pencil.py, adaptive.py) share this module's tables and its carrier-phase step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from labapp.config import ConfigError
from labapp.ranging.compression import PulseCompressor
from labapp.ranging.fits import FitCache
from labapp.ranging.params import check_range, paper_samples_m
from labapp.ranging.peaks import peaks
from labapp.ranging.refine import parabolic_offset

DEFAULT_NFFT = 2048
_NARROWING = (1.0, 0.25, 0.0625)  # parabola spacings, as fractions of the starting uncertainty


class Dechirper:
    """Envelope of a window on a coarse delay grid, by dechirp and FFT."""

    def __init__(self, comp: PulseCompressor, nfft: int = DEFAULT_NFFT) -> None:
        import scipy.fft  # 0.3 s to import: on first use, not when the registry loads

        self.comp = comp
        self.nfft = int(nfft)
        self.conjugate = dechirp_reference(comp)
        rate = comp.chirp.rate_hz_per_s
        nu = scipy.fft.fftfreq(self.nfft, 1.0 / comp.fs_hz)
        lags = -nu / rate * comp.fs_hz
        inside = (lags >= comp.lags[0]) & (lags <= comp.lags[-1])
        order = np.argsort(lags[inside])
        self.bins = np.flatnonzero(inside)[order]
        self.lags = lags[self.bins]

    @cached_property
    def lag_step(self) -> float:
        """Delay between envelope points, in lags."""
        return self.comp.fs_hz ** 2 / (self.nfft * abs(self.comp.chirp.rate_hz_per_s))

    def envelope(self, windows: np.ndarray) -> np.ndarray:
        """|R| at self.lags for one window (n_rx,) or a batch (n, n_rx)."""
        import scipy.fft

        w = np.asarray(windows, dtype=float)
        spectrum = scipy.fft.fft(w * self.conjugate, self.nfft, axis=-1)
        return np.abs(spectrum[..., self.bins])

    def samples_for_distance(self, distance_m: float) -> int:
        """A distance in envelope points (at least 1)."""
        lags = distance_m * self.comp.fs_hz / self.comp.sound_speed_mps
        return max(1, round(lags / self.lag_step))


def dechirp_reference(comp: PulseCompressor) -> np.ndarray:
    """exp(-j phase(t_n)) at the window's sample instants: multiplying by it dechirps the
    window. The chirp's phase law, not the chirp itself, so a window that runs past the
    chirp's end still turns every echo into one whole tone."""
    t = comp.wake_delay_s + np.arange(comp.n_rx) / comp.fs_hz
    return np.exp(-1j * comp.chirp.phase(t))


def lobe_top(comp: PulseCompressor, windows: np.ndarray, lags: np.ndarray, within: float
             ) -> np.ndarray:
    """The top of the exact (quadrature) envelope lobe within +- `within` lags of each lag:
    windows (n, n_rx), lags (n,).

    Three parabolas through the exact envelope, each four times narrower; the lobe is about
    250 lags wide (-3 dB), so near its top a parabola is accurate to far below a micrometre.
    """
    lags = np.array(lags, dtype=float)
    for fraction in _NARROWING:
        step = max(2.0 * within * fraction, 0.1)  # a parabola moves at most half a step
        at = lags[:, None] + step * np.array([-1.0, 0.0, 1.0])
        left, mid, right = comp.quadrature_envelope(windows, at).T
        lags += step * parabolic_offset(left, mid, right)
    return lags


def samples_per_cycle(comp: PulseCompressor, lag: np.ndarray | float) -> np.ndarray:
    """The carrier period, in samples, of an echo at this lag (mid-window frequency);
    elementwise for an array of lags."""
    t = comp.wake_delay_s + (0.5 * (comp.n_rx - 1) - np.asarray(lag)) / comp.fs_hz
    return comp.fs_hz / comp.chirp.instantaneous_frequency_hz(t)


def measured_gain(comp: PulseCompressor, lag: np.ndarray) -> np.ndarray:
    """The chain's calibrated gain beyond the model (PulseCompressor.measured_gain; 1 without
    one) at each lag's mid-window frequency. First-path rules divide echo amplitudes by it:
    a later echo is heard higher in the descending chirp, so a transducer resonant above
    the direct path's frequency makes echoes look stronger than they are."""
    lag = np.asarray(lag, dtype=float)
    if comp.measured_gain is None:
        return np.ones(lag.shape)
    return comp.measured_gain(comp.fs_hz / samples_per_cycle(comp, lag))


def first_path(comp: PulseCompressor, lags: np.ndarray, amplitudes: np.ndarray,
               fraction: float) -> int:
    """The index of the earliest component (lags in order of delay) whose amplitude,
    divided by the chain's calibrated gain at its frequency (measured_gain), is at least
    `fraction` of the strongest's: the first-path rule of the pencil and the echo fit."""
    heard = np.abs(amplitudes) / measured_gain(comp, lags)
    return int(np.argmax(heard >= fraction * heard.max()))


def carrier_phase_lag(comp: PulseCompressor, lag: np.ndarray | float,
                      amplitude: np.ndarray | complex, phase_offset_rad: float = 0.0
                      ) -> np.ndarray:
    """Move lag to the carrier crest nearest it, reading the echo's phase (elementwise).

    An echo delayed by tau heard at lag = tau + delta has the phase 2 pi f delta / fs; knowing
    the phase the path adds (phase_offset_rad: zero in simulation, a calibration constant on
    hardware) gives delta within +- half a carrier period. A lag already off by more than half
    a period lands on a neighbouring crest (a cycle slip, about 1 cm).
    """
    wrapped = _remainder(np.angle(amplitude) - phase_offset_rad, 2.0 * math.pi)
    theta = np.asarray(wrapped, dtype=float)
    return lag - theta / (2.0 * math.pi) * samples_per_cycle(comp, lag)


_remainder = np.frompyfunc(math.remainder, 2, 1)  # IEEE remainder: the angle into [-pi, pi]


def finish_lags(comp: PulseCompressor, windows: np.ndarray, lags: np.ndarray,
                amplitudes: np.ndarray | None, carrier_phase: bool, phase_offset_rad: float
                ) -> np.ndarray:
    """The carrier-phase step on each window's located echo, windows (n, n_rx) and lags (n,)
    (amplitudes re-measured if not given), or the lags themselves without it: how every
    estimator beyond the paper ends."""
    if not carrier_phase:
        return lags
    if amplitudes is None:
        amplitudes = comp.complex_amplitude(windows, lags[:, None])[:, 0]
    return carrier_phase_lag(comp, lags, amplitudes, phase_offset_rad)


@lru_cache(maxsize=16)
def cached_dechirper(comp: PulseCompressor, nfft: int) -> Dechirper:
    """The Dechirper of a compressor, built once: a table of its layout alone (a compressor
    holds no per-window state), so the cache changes no result."""
    return Dechirper(comp, nfft)


def check_nfft(name: str, nfft: int) -> None:
    if not (isinstance(nfft, int) and 256 <= nfft <= 65536 and nfft & (nfft - 1) == 0):
        raise ConfigError(f"{name}.nfft = {nfft!r} is not allowed: it must be a power of two "
                          "from 256 to 65536.")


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
        check_nfft("dechirp-phase", self.nfft)
        check_range("dechirp-phase.phase_offset_rad", self.phase_offset_rad, -np.pi, np.pi,
                    "it must be an angle from -pi to pi")


def locate_dechirp_phase(windows: np.ndarray, comp: PulseCompressor,
                         sets: Sequence[DechirpPhaseParams],
                         fits: FitCache | None = None) -> np.ndarray:
    """Fractional lags (n_sets, n), NaN where the envelope has no peak. Shares no fit (fits
    is accepted as every locator's is)."""
    out = np.full((len(sets), windows.shape[0]), np.nan)
    for j, p in enumerate(sets):
        dc = cached_dechirper(comp, p.nfft)
        spacing = dc.samples_for_distance(p.min_peak_distance_m)
        rows, starts = [], []
        for i, env in enumerate(dc.envelope(windows)):
            found = peaks(env, spacing)[0]
            if found.size:
                heights = env[found]
                rows.append(i)
                starts.append(dc.lags[found[np.argmax(heights >= p.first_peak_fraction
                                                      * heights.max())]])
        if rows:
            w = windows[rows]
            lags = lobe_top(comp, w, np.array(starts), dc.lag_step)
            out[j, rows] = finish_lags(comp, w, lags, None, p.carrier_phase,
                                       p.phase_offset_rad)
    return out
