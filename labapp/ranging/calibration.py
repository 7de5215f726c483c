"""Calibration of the receive chain: its phase versus frequency, measured at known distances.

The carrier-phase estimators read an echo's delay from its phase, so they need the chain's
phase psi(f) beyond the modelled front end (speaker, microphone, filter stages, trigger
latency); the matched reference of every estimator needs it too. A window recorded at a
known distance measures it over the 667 Hz the chirp sweeps in that window: with u the
modelled reference at the true delay, the window is Re[g e^{j psi(f(t))} u(t)] plus echoes
and noise, so the linear least-squares fit window ~ Re[(a + b s) u] over the centred sample
index s gives psi = arg a at the window's centre frequency and its slope from Im(b / a).
Points at several distances hear several parts of the chirp; their phases are unwrapped along
frequency with the median slope and one polynomial (through the phases only, weighted least
squares) joins them; outside the frequencies measured it continues as a straight line (a
constant group delay), since a polynomial diverges there. Its degree (1 to MAX_DEGREE) is
chosen on the data: the one whose fits without each point predict that point's phase best
(leave-one-point-out cross-validation). A fixed degree cannot serve every chain: five
echo-biased phases (about 0.1 rad each) support a straight line for most, and a higher
degree there bends the group delay by tens of microseconds (docs/calibration.md); a chain
whose phase curves more than the echoes' bias, with points to show it, gets the curve.

The result multiplies the modelled front end (CalibratedBandPass), so the reference, the fits'
segments and the pencil's group delay all see it without any estimator knowing.

The gain: |a| with the direct path's spreading and air absorption removed is the chain's gain
beyond the model at that frequency, up to a constant. Its trend over the points' frequencies
(a least-squares line in ln|C|) is what the first-path rules divide echo amplitudes by
(dechirp.measured_gain), continued over the band: echoes are heard higher in the descending
chirp than any direct path of the grid, and a resonant transducer there makes them look
louder than the direct path. It stays out of the matched reference: reshaping the reference
by a gain extrapolated beyond the points made peak prominence worse (docs/calibration.md).

Repetitions: the windows recorded at one point are first fused coherently (ranging.fusion:
aligned to sub-sample, averaged), so the fit sees their noise divided by their number and
their trigger jitter averaged; each phase carries its standard error (the least-squares
covariance with the out-of-band noise, plus the spread of the aligned triggers), which
weights the fit and gives the calibration's own phase uncertainty (phase_sigma). What the
repetitions cannot remove is the echoes' bias of each point's phase (about 0.1 rad in the
paper's room, the same at 20 and 40 dB): ECHO_FLOOR_RAD, a floor on every sample's error.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from labapp.acoustics.transducers import BandPass
from labapp.errors import UserError
from labapp.ranging.compression import PulseCompressor

MAX_DEGREE = 3  # the highest degree the leave-one-point-out choice considers (chosen_degree)
MERGE_HZ = 200.0  # points whose windows are centred this close measure the same frequencies
SCALE_HZ = 1000.0  # the polynomial's variable is (f - centre) / SCALE_HZ
ROBUST_RAD = 0.3  # residuals beyond this (rad, or a slope's over the half band) count less
ECHO_FLOOR_RAD = 0.1  # a point's phase bias by its echoes (measured: 0.07..0.10 rad at 20 dB
# and at 40 dB alike, docs/calibration.md): repetitions do not average it
GAIN_SIGNIFICANCE = 2.0  # standard errors a gain slope must reach to be used (gain_slope)
CREST_TOLERANCE_RAD = 0.2  # calibration phase error the crest choice tolerates (measured,
# docs/calibration.md: up to 0.4 rad moved 1 % of adaptive's windows at 20 to 30 dB)
CREST_TOLERANCE_S = 5e-6  # calibration group-delay error adaptive tolerates (measured: a pure
# group-delay error on the exact model moved 1 % of its 20 dB windows off their crest at 5 us
# and 3 to 5 % at 8 to 12 us with the 1 ms window; at 1.5 ms, 1 % at 8 us)


@dataclass(frozen=True)
class PhaseSample:
    """What windows at one known distance measured: the chain's extra phase (rad) and its
    slope (rad/Hz) at frequency_hz, from `windows` windows."""

    frequency_hz: float
    phase_rad: float
    slope_rad_per_hz: float
    windows: int
    phase_sigma_rad: float = 0.0  # standard error from noise and trigger jitter (0: unknown)
    slope_sigma_rad_per_hz: float = 0.0
    log_gain: float = math.nan  # ln of the chain's gain beyond the model, up to a constant


def measure_window(comp: PulseCompressor, window: np.ndarray, true_lag: float
                   ) -> tuple[float, complex, complex]:
    """(centre frequency, a, b) of the least-squares fit window ~ Re[(a + b s) u(true_lag)]."""
    f_mid, a, b, _, _ = _measure(comp, np.asarray(window, dtype=float), true_lag)
    return f_mid, a, b


def _measure(comp: PulseCompressor, window: np.ndarray, true_lag: float
             ) -> tuple[float, complex, complex, float, float]:
    """measure_window's fit and the standard errors of arg a and of the slope Im(b / a) per
    sample, from its covariance with the window's out-of-band noise variance."""
    from labapp.ranging.snr import noise_variance

    u = comp.segment(np.array([true_lag]))[0]
    s = np.arange(comp.n_rx) - 0.5 * (comp.n_rx - 1)
    design = np.stack([u.real, -u.imag, s * u.real, -s * u.imag], axis=1)
    coef = np.linalg.lstsq(design, window, rcond=None)[0]
    t_mid = comp.wake_delay_s + (0.5 * (comp.n_rx - 1) - true_lag) / comp.fs_hz
    f_mid = float(comp.chirp.instantaneous_frequency_hz(np.asarray(t_mid)))
    a, b = complex(coef[0], coef[1]), complex(coef[2], coef[3])
    if a == 0:
        return f_mid, a, b, math.inf, math.inf
    cov = float(noise_variance(comp, window[None, :])[0]) * np.linalg.pinv(design.T @ design)
    d_phase = np.array([-(coef[1]) / abs(a) ** 2, coef[0] / abs(a) ** 2, 0.0, 0.0])
    d_slope = np.array([(-b / a ** 2).imag, (-1j * b / a ** 2).imag, (1 / a).imag,
                        (1j / a).imag])
    return (f_mid, a, b, float(np.sqrt(d_phase @ cov @ d_phase)),
            float(np.sqrt(d_slope @ cov @ d_slope)))


def point_window(comp: PulseCompressor, windows: np.ndarray, true_lag: float
                 ) -> tuple[np.ndarray, float, float]:
    """The windows (R, n_rx) of one known-distance point fused coherently (ranging.fusion),
    the true lag on the fused window's clock (window 0's, referred by the windows' mean
    clock, as Fused.distance_m does) and that lag's standard error from the spread of the
    aligned triggers (0 for one window: its jitter is not observable)."""
    from labapp.ranging.fusion import align

    w = np.atleast_2d(np.asarray(windows, dtype=float))
    if w.shape[0] == 1:
        return w[0], true_lag, 0.0
    alignment = align(comp, w)
    fused = alignment.fused()
    spread = float(np.std(alignment.shifts, ddof=1)) / math.sqrt(w.shape[0])
    return fused.window, true_lag - fused.offset_lags, spread


def noise_ratio(comp_windows: Sequence[tuple[PulseCompressor, np.ndarray, float]]
                ) -> float | None:
    """The windows' noise variance over its out-of-band reading (ranging.snr), measured
    where the noise lives: two windows of one point, aligned (ranging.fusion), differ by
    their noise alone, in band and out, so half their difference's mean square is the
    noise variance the out-of-band reading should have given. The median over every point's
    windows after its first; None when no point has two windows on one clock (a ratio then
    cannot be measured, and 1, white noise, stands)."""
    from labapp.ranging.fusion import MAX_SHIFT_SAMPLES, align
    from labapp.ranging.snr import noise_variance

    ratios = []
    for comp, windows, _ in comp_windows:
        w = np.atleast_2d(np.asarray(windows, dtype=float))
        if w.shape[0] < 2:
            continue
        alignment = align(comp, w)
        read = noise_variance(comp, w) / comp.noise_ratio  # the out-of-band reading itself
        for k in range(1, w.shape[0]):
            # not alignment.agrees, which reads the noise this measures; a window at the
            # shift bound is another signal, and the median outvotes a burst
            if abs(alignment.shifts[k]) >= MAX_SHIFT_SAMPLES - 1e-3:
                continue
            difference = alignment.aligned[k] - alignment.aligned[0]
            inside = np.isfinite(difference)
            measured = 0.5 * float(np.mean(difference[inside] ** 2))
            ratios.append(measured / (0.5 * float(read[0] + read[k])))
    return float(np.median(ratios)) if ratios else None


@dataclass(frozen=True)
class PointMeasure:
    """One known-distance point's windows fused (point_window) and measured (_measure):
    its row of the phase fit (None when it heard nothing), the fused window and the true
    lag on that window's clock."""

    row: tuple[float, complex, float, int, float, float, float] | None
    window: np.ndarray
    fused_lag: float


def point_measures(comp_windows: Sequence[tuple[PulseCompressor, np.ndarray, float]]
                   ) -> list[PointMeasure]:
    """Each (compressor, windows, true lag) fused and measured once, so that fits on subsets
    of the points (a cross-validation) reuse them."""
    out = []
    for comp, windows, lag in comp_windows:
        count = int(np.atleast_2d(windows).shape[0])
        window, fused_lag, lag_sigma = point_window(comp, windows, lag)
        f, a, b, phase_sigma, slope_sigma = _measure(comp, window, fused_lag)
        row = None
        if abs(a) != 0.0:
            hz_per_sample = comp.chirp.rate_hz_per_s / comp.fs_hz
            jitter = 2 * math.pi * f * lag_sigma / comp.fs_hz
            row = (f, a / abs(a), (b / a).imag / hz_per_sample, count,
                   math.hypot(phase_sigma, jitter), slope_sigma / abs(hz_per_sample),
                   _log_gain(abs(a), f, fused_lag * comp.sound_speed_mps / comp.fs_hz))
        out.append(PointMeasure(row, window, fused_lag))
    return out


def phase_samples(comp_windows: Sequence[tuple[PulseCompressor, np.ndarray, float]]
                  ) -> list[PhaseSample]:
    """One PhaseSample per frequency measured, from (compressor, windows, true lag) per
    point: windows (R, n_rx) are fused first (point_window), a 1-D window is one (see
    merged_samples)."""
    return merged_samples(point_measures(comp_windows))


def merged_samples(measures: Sequence[PointMeasure]) -> list[PhaseSample]:
    """The points' measurements as PhaseSamples: points whose windows are centred within
    MERGE_HZ of each other are averaged (their unit complex gains weighted by 1 / sigma^2,
    their median slope), in order of frequency."""
    rows = [m.row for m in measures if m.row is not None]
    if not rows:
        raise UserError("calibration windows = 0 usable is not allowed: every window was "
                        "silent; record at least one capture that hears the chirp.")
    rows.sort(key=lambda r: r[0])
    groups: list[list[tuple[float, complex, float, int, float, float, float]]] = [[rows[0]]]
    for row in rows[1:]:
        if row[0] - groups[-1][0][0] <= MERGE_HZ:
            groups[-1].append(row)
        else:
            groups.append([row])
    out = []
    for g in groups:
        weight = np.array([1.0 / max(r[4], 1e-9) ** 2 for r in g])
        out.append(PhaseSample(
            float(np.mean([r[0] for r in g])),
            float(np.angle(np.sum(weight * np.array([r[1] for r in g])))),
            float(np.median([r[2] for r in g])), int(sum(r[3] for r in g)),
            float(1.0 / math.sqrt(weight.sum())),
            float(np.median([r[5] for r in g]) / math.sqrt(len(g))),
            float(np.mean([r[6] for r in g]))))
    return out


def _log_gain(amplitude: float, frequency_hz: float, distance_m: float) -> float:
    """ln of the chain's gain beyond the model, up to a constant: a direct path's amplitude
    with its spreading (1 / distance) and its ISO 9613-1 air absorption (at 20 C and 50 %,
    which a lab need not have measured: at 40 kHz it is 1.07 to 1.32 dB/m from 30 to 70 %)
    removed."""
    from labapp.acoustics.transducers import air_attenuation_db_per_m
    from labapp.config import EnvironmentConfig

    air = EnvironmentConfig()
    db_per_m = float(air_attenuation_db_per_m(np.array(frequency_hz), air.temperature_c,
                                              air.relative_humidity_pct, air.pressure_kpa))
    return math.log(amplitude * distance_m) + db_per_m * distance_m * math.log(10) / 20


@dataclass(frozen=True)
class PhaseCorrection:
    """psi(f): a polynomial in (f - centre_hz) / SCALE_HZ on [low_hz, high_hz], straight
    lines beyond; and the trend of the chain's gain measured at the calibration's
    frequencies (relative_gain). Frozen and hashable (it is part of a compressor's layout)."""

    coefficients: tuple[float, ...]  # lowest degree first
    centre_hz: float
    low_hz: float
    high_hz: float
    log_gain_slope_per_hz: float = 0.0  # the measured gain's trend: d ln|C| / df (0: flat)
    noise_ratio: float = 1.0  # the windows' noise variance over its out-of-band reading

    def relative_gain(self, frequency_hz: np.ndarray) -> np.ndarray:
        """The chain's measured gain beyond the model, relative to centre_hz: its trend over
        the calibration's frequencies, continued beyond them as the phase's is (later
        echoes are heard above every frequency a grid point's direct path reaches: 27 to
        31 kHz in the paper's room, docs/calibration.md)."""
        f = np.asarray(frequency_hz, dtype=float)
        return np.asarray(np.exp(self.log_gain_slope_per_hz * (f - self.centre_hz)))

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


def _rows(samples: Sequence[PhaseSample], centre: float, degree: int, half_band_hz: float
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The weighted least-squares rows (design, target, each row's noise): a phase row per
    sample, weighted by 1 / sqrt(sigma^2 + ECHO_FLOOR_RAD^2); with a single sample also its
    slope row, which counts as a phase row over half_band_hz (the window's half sweep).
    With several, the slopes only unwrap: one window's slope is its echoes' as much as the
    chain's (+-0.5 rad/kHz, 80 us of group delay, in the paper's room)."""
    f = np.array([s.frequency_hz for s in samples])
    x = (f - centre) / SCALE_HZ
    powers = np.arange(degree + 1)
    values = x[:, None] ** powers
    slopes = np.where(powers > 0, powers * x[:, None] ** np.maximum(powers - 1, 0), 0.0)
    lever = half_band_hz / SCALE_HZ
    sigma = np.array([s.phase_sigma_rad for s in samples])
    weight = 1.0 / np.sqrt(sigma ** 2 + ECHO_FLOOR_RAD ** 2)
    slope = np.array([s.slope_rad_per_hz for s in samples])
    slope_sigma = np.array([s.slope_sigma_rad_per_hz for s in samples])
    phases = np.array([s.phase_rad for s in samples])
    if len(samples) > 1:
        return values * weight[:, None], phases * weight, sigma * weight
    design = np.concatenate([values * weight[:, None], slopes * (lever * weight)[:, None]])
    target = np.concatenate([phases * weight, slope * SCALE_HZ * lever * weight])
    noise = np.concatenate([sigma * weight, slope_sigma * half_band_hz * weight])
    return design, target, noise


def fit_correction(samples: Sequence[PhaseSample], half_band_hz: float,
                   degree: int | None = None) -> PhaseCorrection:
    """The polynomial through the samples' phases (unwrapped along frequency with their
    median slope), fitted robustly and each weighted by its standard error (_rows), of the
    given degree or (None) of chosen_degree's; one sample: its phase and slope, degree 1."""
    from scipy.optimize import least_squares  # 0.3 s to import: only when calibrating
    samples = unwrapped(samples)
    f = np.array([s.frequency_hz for s in samples])
    centre = float(np.mean(f))
    if degree is None:
        degree = chosen_degree(samples, half_band_hz)
    degree = min(degree, max(f.size - 1, 1))
    design, target, _ = _rows(samples, centre, degree, half_band_hz)
    start = np.linalg.lstsq(design, target, rcond=None)[0]
    # robust (soft L1 beyond ROBUST_RAD): an echo that bends one window's phase or slope
    # moves the curve little
    coefficients = least_squares(lambda c: design @ c - target, start, loss="soft_l1",
                                 f_scale=ROBUST_RAD).x
    return PhaseCorrection(tuple(float(c) for c in coefficients), centre,
                           float(f.min() - half_band_hz), float(f.max() + half_band_hz),
                           gain_slope(samples))


def gain_slope(samples: Sequence[PhaseSample]) -> float:
    """The gain trend the first-path rules use: gain_trend's slope, or 0 where it is within
    GAIN_SIGNIFICANCE standard errors of 0. Points that hear nearly the same frequencies
    (the five nearest the speaker: 700 Hz) give a slope of their echoes, which the
    band-wide extrapolation would multiply."""
    slope, sigma = gain_trend(samples)
    return slope if abs(slope) >= GAIN_SIGNIFICANCE * sigma else 0.0


def gain_trend(samples: Sequence[PhaseSample]) -> tuple[float, float]:
    """The least-squares slope of the samples' log gains over frequency (1/Hz) and its
    standard error, from their scatter about the line but never below ECHO_FLOOR_RAD per
    sample (a complex echo bias moves ln|a| as much as arg a); (0, inf) with fewer than two
    frequencies measured."""
    measured = [(s.frequency_hz, s.log_gain) for s in samples if math.isfinite(s.log_gain)]
    if len({f for f, _ in measured}) < 2:
        return 0.0, math.inf
    f, log_gain = np.array(measured).T
    x = f - f.mean()
    slope = float(x @ (log_gain - log_gain.mean()) / (x @ x))
    residual = log_gain - log_gain.mean() - slope * x
    scatter = float(residual @ residual) / (x.size - 2) if x.size > 2 else 0.0
    return slope, math.sqrt(max(scatter, ECHO_FLOOR_RAD ** 2) / float(x @ x))


def chosen_degree(samples: Sequence[PhaseSample], half_band_hz: float) -> int:
    """The degree (1 .. MAX_DEGREE, at most K - 2 for K samples so that every fit without a
    point is determined) whose weighted fits without each sample predict its phase best:
    the sum of the weighted squared prediction errors, the smallest degree on a tie.
    Scale-free: a common floor on the weights (ECHO_FLOOR_RAD) does not change it."""
    samples = unwrapped(samples)
    highest = min(MAX_DEGREE, len(samples) - 2)
    if highest <= 1:
        return 1
    centre = float(np.mean([s.frequency_hz for s in samples]))
    scores = []
    for degree in range(1, highest + 1):
        design, target, _ = _rows(samples, centre, degree, half_band_hz)
        score = 0.0
        for i in range(len(samples)):
            rest = np.arange(len(samples)) != i
            c = np.linalg.lstsq(design[rest], target[rest], rcond=None)[0]
            score += float(design[i] @ c - target[i]) ** 2
        scores.append(score)
    return int(np.argmin(scores)) + 1  # the first (smallest degree) on a tie


def unwrapped(samples: Sequence[PhaseSample]) -> list[PhaseSample]:
    """The samples' phases unwrapped along frequency: the median slope (one window's slope
    can be an echo's, not trusted alone) predicts each step."""
    out = [samples[0]]
    typical = float(np.median([s.slope_rad_per_hz for s in samples]))
    for s in samples[1:]:
        predicted = out[-1].phase_rad + typical * (s.frequency_hz - out[-1].frequency_hz)
        turns = round((predicted - s.phase_rad) / (2 * math.pi))
        out.append(replace(s, phase_rad=s.phase_rad + 2 * math.pi * turns))
    return out


def phase_sigma(samples: Sequence[PhaseSample], correction: PhaseCorrection,
                half_band_hz: float) -> float:
    """The fitted phase's largest standard error over the band measured, from the samples'
    noise and jitter (the linear least squares' covariance; the echoes' bias excluded):
    what more windows per point reduce, as 1 / sqrt(windows)."""
    cov, x = _covariance(samples, correction, half_band_hz)
    basis = x[:, None] ** np.arange(cov.shape[0])
    return float(np.sqrt(np.max(np.einsum("ij,jk,ik->i", basis, cov, basis))))


def delay_sigma(samples: Sequence[PhaseSample], correction: PhaseCorrection,
                half_band_hz: float) -> float:
    """The fitted group delay's largest standard error (s) over the band measured, from the
    samples' whole error: the scatter of their phases about the fit (the reduced chi-square
    of the weighted fit, so the echoes' bias as measured, not assumed), never below their
    noise and jitter alone. The echoes' part falls only with points at other distances,
    not with more windows per point; a higher degree raises it."""
    unwrapped_samples = unwrapped(samples)
    degree = len(correction.coefficients) - 1
    design, target, _ = _rows(unwrapped_samples, correction.centre_hz, degree, half_band_hz)
    spare = design.shape[0] - design.shape[1]
    residual = design @ np.array(correction.coefficients) - target
    scale = float(residual @ residual) / spare if spare > 0 else 1.0
    noise_cov, x = _covariance(samples, correction, half_band_hz)
    pinv = np.linalg.pinv(design)
    powers = np.arange(degree + 1)
    basis = np.where(powers > 0, powers * x[:, None] ** np.maximum(powers - 1, 0), 0.0)
    slope = max(float(np.max(np.einsum("ij,jk,ik->i", basis, cov, basis)))
                for cov in (scale * pinv @ pinv.T, noise_cov))  # (rad per SCALE_HZ)^2
    return math.sqrt(slope) / SCALE_HZ / (2 * math.pi)


def _covariance(samples: Sequence[PhaseSample], correction: PhaseCorrection,
                half_band_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """The coefficients' covariance of correction's linear least squares from the samples'
    noise and jitter, and 64 points spanning the band measured on the polynomial's
    variable."""
    degree = len(correction.coefficients) - 1
    design, _, noise = _rows(samples, correction.centre_hz, degree, half_band_hz)
    pinv = np.linalg.pinv(design)
    x = (np.linspace(correction.low_hz, correction.high_hz, 64) - correction.centre_hz) / SCALE_HZ
    return (pinv * noise ** 2) @ pinv.T, x


def accuracy_warning(sigma_rad: float, windows_per_point: int) -> str | None:
    """One sentence when the calibration's phase uncertainty exceeds what the crest choice
    tolerates, naming the windows per point that would bring it within (sigma falls as
    1 / sqrt(windows))."""
    if sigma_rad <= CREST_TOLERANCE_RAD:
        return None
    needed = math.ceil(windows_per_point * (sigma_rad / CREST_TOLERANCE_RAD) ** 2)
    return (f"calibration phase uncertainty = {sigma_rad:.2f} rad exceeds the "
            f"{CREST_TOLERANCE_RAD:g} rad the crest choice tolerates, so the calibrated "
            f"estimates may slip a crest: record at least {needed} windows per point (now "
            f"{windows_per_point}).")


def delay_warning(sigma_s: float, frequencies: int) -> str | None:
    """One sentence when the calibration's group-delay uncertainty (delay_sigma) exceeds
    what the crest choice tolerates: the crest slips on a group-delay error even where the
    phase is right. More windows per point do not help (the echoes' bias is the same in
    each); points at other distances do."""
    if sigma_s <= CREST_TOLERANCE_S:
        return None
    return (f"calibration group-delay uncertainty = {sigma_s * 1e6:.1f} us exceeds the "
            f"{CREST_TOLERANCE_S * 1e6:g} us the crest choice tolerates, so the calibrated "
            "estimates may slip a crest: add points at other distances (these points hear "
            f"{frequencies} {'part' if frequencies == 1 else 'parts'} of the band; more "
            "windows per point do not reduce the "
            "echoes' part).")


def coverage_warning(correction: PhaseCorrection, needed_hz: tuple[float, float]
                     ) -> str | None:
    """One sentence when windows to be processed hear frequencies no calibration point's
    slice reached (the phase is extrapolated there, not measured), naming that band."""
    low, high = needed_hz
    missing = [(lo, hi) for lo, hi in ((low, min(high, correction.low_hz)),
                                       (max(low, correction.high_hz), high)) if hi - lo > 1.0]
    if not missing:
        return None
    bands = " and ".join(f"{lo:.0f}..{hi:.0f} Hz" for lo, hi in missing)
    return (f"calibration band = {correction.low_hz:.0f}..{correction.high_hz:.0f} Hz does not "
            f"cover {bands}, which these windows hear: the phase there is extrapolated, not "
            "measured; add a calibration point at a distance that hears it.")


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

    def measured_gain(self, frequency_hz: np.ndarray) -> np.ndarray:
        if self.correction is None:
            return super().measured_gain(frequency_hz)
        return self.correction.relative_gain(frequency_hz)

    @property
    def noise_ratio(self) -> float:
        return 1.0 if self.correction is None else self.correction.noise_ratio


def calibrated(front_end: BandPass | None, correction: PhaseCorrection) -> CalibratedBandPass:
    """The front end a calibration makes of the modelled one (None: no band-pass modelled)."""
    if front_end is None:
        return CalibratedBandPass(correction=correction, modelled=False)
    return CalibratedBandPass(front_end.low_hz, front_end.high_hz, front_end.order, correction)
