"""Calibration against receivers labapp's model does not contain (docs/calibration.md).

The paper's room (alpha 0.3, physical mode, 20 dB, 12-bit) heard through each receiver of
acoustics.receivers, whose response labapp does not know: the estimators run with the
modelled front end (uncalibrated), then with a calibration made from CALIBRATION_POINTS grid
points at known distances (CALIBRATION_REPEATS noisy windows each), which are then left out
of the statistics of both. Same noise draws for both (paired).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from labapp.acoustics.noise import add_noise
from labapp.acoustics.receivers import RECEIVERS, ForeignReceiver
from labapp.jobs import Batch, Processing, run_jobs
from labapp.ranging.calibration import (
    PhaseCorrection,
    calibrated,
    fit_correction,
    phase_samples,
)
from labapp.ranging.estimators import EstimatorRun, get, run_label
from labapp.ranging.stats import absolute_errors
from labapp.simulate.engine import full_scale_v, seeds
from labapp.simulate.scene import SIMULATION_PPF, Scene, paper_grid
from labapp.simulate.studies import StudyOptions
from labapp.waveforms import quantize

SNR_DB = 20.0
ALPHA = 0.3
CALIBRATION_POINTS = 5
CALIBRATION_REPEATS = 3
GRID_STEP = 2  # every other microphone of the 600 (moderate on a shared CPU)
# chosen on these (docs/calibration.md); the others are the held-out evaluation
TUNING_RECEIVERS = ("butter4", "cheby1-4")
EVALUATION_RECEIVERS = ("butter8", "ellip-3", "bessel4", "resonant-40k",
                        "resonant-38k-latency3us", "butter4-latency5us")
CONTROL_RECEIVERS = ("butter2",)  # labapp's own model through the independent path


def study_runs() -> tuple[EstimatorRun, ...]:
    return (EstimatorRun(get("adaptive"), get("adaptive").params_type()),
            EstimatorRun(get("dechirp-phase"), get("dechirp-phase").params_type()),
            EstimatorRun(get("peak-prominence"),
                         get("peak-prominence").params_type(ppf=SIMULATION_PPF)))


def calibration_points(distances_m: np.ndarray, n: int = CALIBRATION_POINTS) -> np.ndarray:
    """n points spread over the grid's distances (its quantiles 1/(2n) .. 1 - 1/(2n)), so
    their windows hear n parts of the chirp's band."""
    order = np.argsort(distances_m)
    ranks = np.round((np.arange(n) + 0.5) / n * (order.size - 1)).astype(int)
    return np.sort(order[ranks])


@dataclass(frozen=True)
class ReceiverResult:
    receiver: str
    tuned_on: bool
    correction: PhaseCorrection
    p50: dict[tuple[str, bool], float]  # (run label, calibrated) -> metres
    p95: dict[tuple[str, bool], float]
    n: int


def noisy(clean: np.ndarray, snr_db: float, seed: int, full_scale: float, repeats: int
          ) -> np.ndarray:
    """Windows as jobs.process makes them: noise at snr_db, then the 12-bit ADC."""
    windows = add_noise(np.repeat(clean, repeats, axis=0), snr_db, np.random.default_rng(seed))
    return quantize(windows, 12, -full_scale, full_scale).volts


def receiver_result(scene: Scene, receivers: np.ndarray, rx: ForeignReceiver,
                    runs: Sequence[EstimatorRun], seed: int, options: StudyOptions
                    ) -> ReceiverResult:
    clean = rx.windows(scene.channel(), receivers, scene.sample_times_s())
    truth = scene.distances_m(receivers)
    fsv = full_scale_v(clean, [SNR_DB])
    base = scene.processing(tuple(runs), False, 12, fsv)
    comp = base.compressor()
    chosen = calibration_points(truth)
    cal_seed, eval_seed = seeds(seed, 2)
    cal_windows = noisy(clean[chosen], SNR_DB, cal_seed, fsv, CALIBRATION_REPEATS)
    lags = np.repeat(truth[chosen], CALIBRATION_REPEATS) * comp.fs_hz / comp.sound_speed_mps
    samples = phase_samples([(comp, w, float(lag)) for w, lag in zip(cal_windows, lags,
                                                                      strict=True)])
    half_band = 0.5 * abs(comp.chirp.rate_hz_per_s) * comp.n_rx / comp.fs_hz
    correction = fit_correction(samples, half_band)
    with_cal: Processing = replace(base, front_end=calibrated(base.front_end, correction))
    keep = np.setdiff1d(np.arange(truth.size), chosen)
    jobs = [(p, Batch(clean[keep], SNR_DB, 1, eval_seed)) for p in (base, with_cal)]
    parts = run_jobs(jobs, f"calibration {rx.name}", options.workers)
    p50, p95 = {}, {}
    for flag, part in zip((False, True), parts, strict=True):
        for run in runs:
            e = absolute_errors(part[run.label], truth[keep])
            p50[run.label, flag] = float(np.nanpercentile(e, 50))
            p95[run.label, flag] = float(np.nanpercentile(e, 95))
    return ReceiverResult(rx.name, rx.name in TUNING_RECEIVERS, correction, p50, p95,
                          int(keep.size))


def calibration_study(options: StudyOptions, names: Sequence[str] | None = None
                      ) -> list[ReceiverResult]:
    names = list(names or (*CONTROL_RECEIVERS, *TUNING_RECEIVERS, *EVALUATION_RECEIVERS))
    scene = Scene("physical", ALPHA)
    receivers = paper_grid().xyz()[::GRID_STEP]
    runs = study_runs()
    return [receiver_result(scene, receivers, RECEIVERS[name], runs, s, options)
            for name, s in zip(names, seeds(options.seed, len(names)), strict=True)]


def table(results: Sequence[ReceiverResult]) -> pd.DataFrame:
    rows = []
    for r in results:
        row: dict[str, object] = {"receiver": r.receiver,
                                  "role": "tuning" if r.tuned_on else (
                                      "control" if r.receiver in CONTROL_RECEIVERS
                                      else "held out")}
        for (label, flag), v in r.p50.items():
            kind = "cal" if flag else "uncal"
            row[f"{label} {kind} P50"] = v
            row[f"{label} {kind} P95"] = r.p95[label, flag]
        rows.append(row)
    return pd.DataFrame(rows)


def recommended_label() -> str:
    return run_label("adaptive")
