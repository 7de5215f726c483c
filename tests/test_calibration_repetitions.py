"""Calibration from repeated windows per point: its error against the true response falls with
the repetitions, its own standard error says so, and the warnings fire when they should."""

import numpy as np
import pytest

from labapp.acoustics.noise import add_noise
from labapp.acoustics.receivers import ForeignReceiver
from labapp.ranging.calibration import (
    CREST_TOLERANCE_RAD,
    CREST_TOLERANCE_S,
    PhaseCorrection,
    PhaseSample,
    accuracy_warning,
    coverage_warning,
    delay_sigma,
    delay_warning,
    fit_correction,
    phase_samples,
    phase_sigma,
)
from labapp.simulate.fusion_study import JITTER_STEPS, _jittered
from labapp.simulate.scene import Scene

DISTANCES_M = (0.5, 1.5, 2.5, 3.5, 4.5)
LATENCY_S = 5e-6  # psi(f) = 2 pi f latency: exactly within the fit's degree


def _calibrate(repetitions: int, snr_db: float, seed: int):
    """5 known distances in an anechoic room, heard `repetitions` times each through a
    receiver 5 us late, triggers jittering up to one sample, noise at snr_db."""
    scene = Scene("physical", 0.3, room_size_m=(12.0, 12.0, 3.0), source_xyz=(1.0, 1.0, 1.5),
                  max_reflections=0)
    receivers = np.array(scene.source_xyz) + np.outer(DISTANCES_M, [0.6, 0.8, 0.0])
    rng = np.random.default_rng(seed)
    jitter = np.floor(rng.uniform(-0.5, 0.5, (len(DISTANCES_M), repetitions))
                      * JITTER_STEPS) / JITTER_STEPS
    rx = ForeignReceiver("late", latency_s=LATENCY_S)
    windows = add_noise(_jittered(scene, receivers, jitter, rx), snr_db, rng)
    comp = scene.processing(()).compressor()
    lags = scene.distances_m(receivers) * comp.fs_hz / comp.sound_speed_mps
    samples = phase_samples([(comp, w, float(lag)) for w, lag in zip(windows, lags,
                                                                      strict=True)])
    half = 0.5 * abs(comp.chirp.rate_hz_per_s) * comp.n_rx / comp.fs_hz
    correction = fit_correction(samples, half)
    f = np.array([s.frequency_hz for s in samples])
    error = np.angle(np.exp(1j * (correction.phase_rad(f) - 2 * np.pi * f * LATENCY_S)))
    return float(np.sqrt(np.mean(error ** 2))), phase_sigma(samples, correction, half)


def test_phase_error_falls_with_repetitions():
    """Against the true response (the latency's 2 pi f tau): 40 windows per point are over
    twice as accurate as 2 (noise and jitter average as 1 / sqrt(R)), over three draws, and
    the fit's standard error follows, within a factor 3 of the error it predicts."""
    few = [_calibrate(2, 10.0, seed) for seed in range(3)]
    many = [_calibrate(40, 10.0, seed) for seed in range(3)]
    few_error = np.sqrt(np.mean([e ** 2 for e, _ in few]))
    many_error = np.sqrt(np.mean([e ** 2 for e, _ in many]))
    assert many_error < 0.5 * few_error
    for error, sigma in ((few_error, np.mean([s for _, s in few])),
                         (many_error, np.mean([s for _, s in many]))):
        assert error / 3 < sigma < 3 * error


def test_accuracy_warning_names_the_windows_needed():
    """From 2 windows per point at 0 dB the fit is too uncertain: one sentence naming the
    windows per point; recording that many brings it within the tolerance; 40 windows at
    20 dB need no warning."""
    _, sigma = _calibrate(2, 0.0, 1)
    warning = accuracy_warning(sigma, 2)
    assert sigma > CREST_TOLERANCE_RAD and warning is not None
    assert warning.endswith("(now 2).") and ". " not in warning  # one sentence
    needed = int(warning.split("at least ")[1].split(" windows")[0])
    _, enough = _calibrate(needed, 0.0, 2)
    assert enough <= 1.3 * CREST_TOLERANCE_RAD
    _, good = _calibrate(40, 20.0, 1)
    assert accuracy_warning(good, 40) is None


def test_coverage_warning_names_the_band_not_measured():
    correction = PhaseCorrection((0.0, 1.0), 28_000.0, 26_500.0, 31_300.0)
    assert coverage_warning(correction, (26_600.0, 31_000.0)) is None
    warning = coverage_warning(correction, (25_300.0, 32_100.0))
    assert warning is not None
    assert "25300..26500 Hz and 31300..32100 Hz" in warning
    assert warning.startswith("calibration band = 26500..31300 Hz does not cover")
    only_high = coverage_warning(correction, (27_000.0, 32_100.0))
    assert only_high is not None and "31300..32100 Hz," in only_high


@pytest.mark.parametrize("sigma", [0.0, CREST_TOLERANCE_RAD])
def test_no_accuracy_warning_within_the_tolerance(sigma):
    assert accuracy_warning(sigma, 3) is None


@pytest.mark.parametrize("scatter_rad", [0.3, 0.03])
def test_delay_sigma_is_the_fitted_group_delay_s_spread(scatter_rad):
    """Five points 1.25 kHz apart whose phases scatter by scatter_rad (an echo bias the
    samples' own sigma, 0.01 rad, does not know): over 300 draws the fitted group delay
    spreads as the straight line's analytic sigma / sqrt(sum (f - mean)^2) / 2 pi (within
    25 %, the robust fit costs a little), and delay_sigma, read from each draw's own
    residuals, says so (RMS within 20 % of the spread); the warning fires for the wide
    scatter only, naming the value and the tolerance."""
    f = np.linspace(26_500.0, 31_500.0, 5)
    rng = np.random.default_rng(0)
    delays, sigmas = [], []
    for _ in range(300):
        phases = 0.4 - 2 * np.pi * f * 20e-6 + scatter_rad * rng.standard_normal(f.size)
        samples = [PhaseSample(fi, float(np.angle(np.exp(1j * p))), -2 * np.pi * 20e-6, 30,
                               0.01) for fi, p in zip(f, phases, strict=True)]
        correction = fit_correction(samples, 333.0, 1)
        delays.append(float(correction.group_delay_s(np.array(29_000.0))))
        sigmas.append(delay_sigma(samples, correction, 333.0))
    analytic = scatter_rad / np.sqrt(np.sum((f - f.mean()) ** 2)) / (2 * np.pi)
    spread = float(np.std(delays))
    assert abs(spread / analytic - 1) < 0.25
    assert abs(np.sqrt(np.mean(np.square(sigmas))) / spread - 1) < 0.2
    typical = float(np.median(sigmas))
    warning = delay_warning(typical, 5)
    if scatter_rad == 0.3:
        assert typical > CREST_TOLERANCE_S and warning is not None
        assert warning.startswith(f"calibration group-delay uncertainty = {typical * 1e6:.1f} "
                                  "us exceeds the 5 us the crest choice tolerates")
        assert "these points hear 5 parts of the band" in warning
        assert warning.count(". ") == 0 and warning.endswith(").")
    else:
        assert typical < CREST_TOLERANCE_S and warning is None
