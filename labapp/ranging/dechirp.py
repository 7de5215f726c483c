"""Stretch processing: the correlation envelope from one short FFT, and the carrier-phase step.

Multiplying the window by the conjugate chirp turns every path into a tone whose frequency is
the chirp rate times its delay (reference.md section 1: reflections arrive at other
instantaneous frequencies). For a chirp whose phase is quadratic the identity is exact:

    sum_n y[n] conj(z(t_n - tau)) = const(tau) * DFT{ y[n] conj(z(t_n)) } at nu = -k tau,

so |FFT| of the dechirped window, zero-padded to nfft, is the analytic envelope |R| on a delay
grid of fs / (nfft |k|) (4.9 cm at 2048 points), wherever the window lies inside the chirp,
for about 4 % of the multiply-accumulates of the direct correlation. What it cannot see (the
front end's group delay, the exact lobe top) the refinement below takes from the closed-form
reference (PulseCompressor.segment).
"""

from __future__ import annotations

import math
from functools import cached_property

import numpy as np
import scipy.fft

from labapp.ranging.compression import PulseCompressor
from labapp.ranging.refine import parabolic_offset

DEFAULT_NFFT = 2048
_NARROWING = (1.0, 0.25, 0.0625)  # parabola spacings, as fractions of the starting uncertainty


class Dechirper:
    """Envelope of a window on a coarse delay grid, by dechirp and FFT."""

    def __init__(self, comp: PulseCompressor, nfft: int = DEFAULT_NFFT) -> None:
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


def lobe_top(comp: PulseCompressor, window: np.ndarray, lag: float, within: float) -> float:
    """The top of the exact (quadrature) envelope lobe within +- `within` lags of lag.

    Three parabolas through the exact envelope, each four times narrower; the lobe is about
    250 lags wide (-3 dB), so near its top a parabola is accurate to far below a micrometre.
    """
    for fraction in _NARROWING:
        step = max(2.0 * within * fraction, 0.1)  # a parabola moves at most half a step
        left, mid, right = comp.quadrature_envelope(window, lag + step * np.array([-1, 0, 1]))
        lag += step * parabolic_offset(left, mid, right)
    return lag


def samples_per_cycle(comp: PulseCompressor, lag: float) -> float:
    """The carrier period, in samples, of an echo at this lag (mid-window frequency)."""
    t = comp.wake_delay_s + (0.5 * (comp.n_rx - 1) - lag) / comp.fs_hz
    return comp.fs_hz / float(comp.chirp.instantaneous_frequency_hz(np.asarray(t)))


def carrier_phase_lag(comp: PulseCompressor, lag: float, amplitude: complex,
                      phase_offset_rad: float = 0.0) -> float:
    """Move lag to the carrier crest nearest it, reading the echo's phase.

    An echo delayed by tau heard at lag = tau + delta has the phase 2 pi f delta / fs; knowing
    the phase the path adds (phase_offset_rad: zero in simulation, a calibration constant on
    hardware) gives delta within +- half a carrier period. A lag already off by more than half
    a period lands on a neighbouring crest (a cycle slip, about 1 cm).
    """
    theta = math.remainder(float(np.angle(amplitude)) - phase_offset_rad, 2.0 * math.pi)
    return lag - theta / (2.0 * math.pi) * samples_per_cycle(comp, lag)
