"""Calibration of the receive chain: its phase versus frequency, measured at known distances.

The carrier-phase estimators read an echo's delay from its phase, so they need the chain's
phase psi(f) beyond the modelled front end (speaker, microphone, filter stages, trigger
latency); the matched reference of every estimator needs it too. A window recorded at a
known distance measures it over the 667 Hz the chirp sweeps in that window: with u the
modelled reference at the true delay, the window is Re[g e^{j psi(f(t))} u(t)] plus echoes
and noise, so the linear least-squares fit window ~ Re[(a + b s) u] over the centred sample
index s gives psi = arg a at the window's centre frequency and its slope from Im(b / a).
Points at several distances hear several parts of the chirp; their phases are unwrapped along
frequency with those slopes and one polynomial (values and slopes, weighted least squares)
joins them; outside the frequencies measured it continues as a straight line (a constant
group delay), since a polynomial diverges there.

The result multiplies the modelled front end (CalibratedBandPass), so the reference, the fits'
segments and the pencil's group delay all see it without any estimator knowing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from labapp.acoustics.transducers import BandPass
from labapp.errors import UserError
from labapp.ranging.compression import PulseCompressor

MAX_DEGREE = 3  # psi(f) is at most cubic: filter phase over a few kHz, without ringing
MERGE_HZ = 200.0  # points whose windows are centred this close measure the same frequencies
SCALE_HZ = 1000.0  # the polynomial's variable is (f - centre) / SCALE_HZ
ROBUST_RAD = 0.3  # residuals beyond this (rad, or a slope's over the half band) count less


@dataclass(frozen=True)
class PhaseSample:
    """What windows at one known distance measured: the chain's extra phase (rad) and its
    slope (rad/Hz) at frequency_hz, from `windows` windows."""

    frequency_hz: float
    phase_rad: float
    slope_rad_per_hz: float
    windows: int


def measure_window(comp: PulseCompressor, window: np.ndarray, true_lag: float
                   ) -> tuple[float, complex, complex]:
    """(centre frequency, a, b) of the least-squares fit window ~ Re[(a + b s) u(true_lag)]."""
    u = comp.segment(np.array([true_lag]))[0]
    s = np.arange(comp.n_rx) - 0.5 * (comp.n_rx - 1)
    design = np.stack([u.real, -u.imag, s * u.real, -s * u.imag], axis=1)
    coef = np.linalg.lstsq(design, np.asarray(window, dtype=float), rcond=None)[0]
    t_mid = comp.wake_delay_s + (0.5 * (comp.n_rx - 1) - true_lag) / comp.fs_hz
    f_mid = float(comp.chirp.instantaneous_frequency_hz(np.asarray(t_mid)))
    return f_mid, complex(coef[0], coef[1]), complex(coef[2], coef[3])


def phase_samples(comp_windows: Sequence[tuple[PulseCompressor, np.ndarray, float]]
                  ) -> list[PhaseSample]:
    """One PhaseSample per frequency measured: the windows (compressor, window, true lag)
    whose centre frequencies lie within MERGE_HZ of each other are averaged (their unit
    complex gains and their slopes), in order of frequency."""
    rows = []
    for comp, window, lag in comp_windows:
        f, a, b = measure_window(comp, window, lag)
        if abs(a) == 0.0:
            continue
        hz_per_sample = comp.chirp.rate_hz_per_s / comp.fs_hz
        rows.append((f, a / abs(a), (b / a).imag / hz_per_sample))
    if not rows:
        raise UserError("calibration windows = 0 usable is not allowed: every window was "
                        "silent; record at least one capture that hears the chirp.")
    rows.sort(key=lambda r: r[0])
    groups: list[list[tuple[float, complex, float]]] = [[rows[0]]]
    for row in rows[1:]:
        if row[0] - groups[-1][0][0] <= MERGE_HZ:
            groups[-1].append(row)
        else:
            groups.append([row])
    return [PhaseSample(float(np.mean([r[0] for r in g])),
                        float(np.angle(np.sum([r[1] for r in g]))),
                        float(np.median([r[2] for r in g])), len(g)) for g in groups]


@dataclass(frozen=True)
class PhaseCorrection:
    """psi(f): a polynomial in (f - centre_hz) / SCALE_HZ on [low_hz, high_hz], straight
    lines beyond. Frozen and hashable (it is part of a compressor's layout)."""

    coefficients: tuple[float, ...]  # lowest degree first
    centre_hz: float
    low_hz: float
    high_hz: float

    def phase_rad(self, frequency_hz: np.ndarray) -> np.ndarray:
        f = np.asarray(frequency_hz, dtype=float)
        poly = np.polynomial.Polynomial(self.coefficients)
        slope = poly.deriv()
        x = (np.clip(f, self.low_hz, self.high_hz) - self.centre_hz) / SCALE_HZ
        beyond = (f - np.clip(f, self.low_hz, self.high_hz)) / SCALE_HZ
        return np.asarray(poly(x) + slope(x) * beyond)

    def group_delay_s(self, frequency_hz: np.ndarray) -> np.ndarray:
        """-d psi / d omega: the delay the chain adds beyond the model."""
        f = np.asarray(frequency_hz, dtype=float)
        x = (np.clip(f, self.low_hz, self.high_hz) - self.centre_hz) / SCALE_HZ
        slope = np.polynomial.Polynomial(self.coefficients).deriv()(x) / SCALE_HZ
        return np.asarray(-slope / (2 * math.pi))


def fit_correction(samples: Sequence[PhaseSample], half_band_hz: float,
                   max_degree: int = MAX_DEGREE) -> PhaseCorrection:
    """The polynomial through the samples' phases (unwrapped along frequency with their
    median slope) and slopes, fitted robustly: degree min(max_degree, 2 K - 1) for K
    samples, each sample weighted by its windows; a slope row counts as a phase row over
    half_band_hz (the window's half sweep, where the slope acts)."""
    from scipy.optimize import least_squares  # 0.3 s to import: only when calibrating
    f = np.array([s.frequency_hz for s in samples])
    slope = np.array([s.slope_rad_per_hz for s in samples])
    phase = np.array([s.phase_rad for s in samples])
    typical = float(np.median(slope))  # one window's slope can be an echo's: not trusted alone
    for k in range(1, phase.size):  # unwrap: the typical slope predicts each step
        predicted = phase[k - 1] + typical * (f[k] - f[k - 1])
        phase[k] += 2 * math.pi * round((predicted - phase[k]) / (2 * math.pi))
    centre = float(np.average(f, weights=[s.windows for s in samples]))
    x = (f - centre) / SCALE_HZ
    degree = min(max_degree, 2 * f.size - 1)
    powers = np.arange(degree + 1)
    values = x[:, None] ** powers
    slopes = np.where(powers > 0, powers * x[:, None] ** np.maximum(powers - 1, 0), 0.0)
    lever = half_band_hz / SCALE_HZ
    weight = np.sqrt([s.windows for s in samples])
    design = np.concatenate([values * weight[:, None], slopes * (lever * weight)[:, None]])
    target = np.concatenate([phase * weight, slope * SCALE_HZ * lever * weight])
    start = np.linalg.lstsq(design, target, rcond=None)[0]
    # robust (soft L1 beyond ROBUST_RAD): an echo that bends one window's phase or slope
    # moves the curve little
    coefficients = least_squares(lambda c: design @ c - target, start, loss="soft_l1",
                                 f_scale=ROBUST_RAD).x
    return PhaseCorrection(tuple(float(c) for c in coefficients), centre,
                           float(f.min() - half_band_hz), float(f.max() + half_band_hz))


@dataclass(frozen=True)
class CalibratedBandPass(BandPass):
    """The modelled band-pass times the calibration's e^{j psi(f)}: the front end a
    compressor matches once a calibration is applied."""

    correction: PhaseCorrection | None = None
    modelled: bool = True  # False: the set-up models no band-pass, only the correction acts

    def response(self, frequency_hz: np.ndarray) -> np.ndarray:
        f = np.asarray(frequency_hz, dtype=float)
        h = super().response(f) if self.modelled else np.ones(f.shape, complex)
        if self.correction is None:
            return h
        return h * np.exp(1j * self.correction.phase_rad(f))


def calibrated(front_end: BandPass | None, correction: PhaseCorrection) -> CalibratedBandPass:
    """The front end a calibration makes of the modelled one (None: no band-pass modelled)."""
    if front_end is None:
        return CalibratedBandPass(correction=correction, modelled=False)
    return CalibratedBandPass(front_end.low_hz, front_end.high_hz, front_end.order, correction)
