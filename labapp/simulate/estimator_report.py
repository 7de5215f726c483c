"""`labapp simulate estimators-report`: docs/estimators.md, the new estimators against the paper's.

Everything in the report is computed by this one command (about 6 minutes on 2 cores): the
tuning on its rooms, the evaluation on other rooms, the paper's room in both modes, the SNR
sweep, the Monte Carlo against the Cramer-Rao bounds and the on-node cost table.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from labapp import __version__
from labapp.acoustics.noise import add_noise, noise_sigma
from labapp.power import PowerBudget
from labapp.ranging import PulseCompressor, estimate_distances
from labapp.ranging.estimators import RECOMMENDED, EstimatorRun
from labapp.ranging.stats import absolute_errors, summarize
from labapp.report import figures
from labapp.simulate import roomsets
from labapp.simulate.crlb import delay_crlb_s
from labapp.simulate.engine import full_scale_v
from labapp.simulate.estimator_study import (
    TARGET_P50_M,
    TARGET_P95_M,
    TUNING_SNR_DB,
    compared_runs,
    cycle_resolution_bound,
    room_set_errors,
    tune,
)
from labapp.simulate.montecarlo import _analytic_with_derivative
from labapp.simulate.report import Report, md_table
from labapp.simulate.scene import (
    ALPHAS,
    MONTE_CARLO_RECEIVER,
    SWEEP_SNR_DB,
    TAU_RX_S,
    Scene,
    paper_grid,
)
from labapp.simulate.studies import PAPER_METHODS, StudyOptions, grid_estimates
from labapp.waveforms import quantize

FIGURES = "figures/estimators"
TUNING_ROOMS, EVALUATION_ROOMS, RECEIVERS_PER_ROOM = 12, 24, 40
MONTE_CARLO_DRAWS = 400
BOUND_STRIDE = 6
BOUND_SPANS_M = (0.5, 1.0, 2.0, 3.0, math.inf)  # inf: every echo unknown
LONG_WINDOW_S = 0.002  # what one longer window buys (the limits section)
RIGHT_CREST_M = 0.0057  # within half a carrier period (about 11 mm) of the truth
MARGIN_SNR_DB = (20.0, 21.0, 22.0, 23.0, 24.0, 26.0)  # how far the 20 dB target is
PP = PAPER_METHODS[2]  # peak prominence at the authors' simulation PPF


def _stats_rows(errors: dict[str, np.ndarray], labels: Sequence[str]) -> list[list[object]]:
    rows: list[list[object]] = []
    for label in labels:
        s = summarize(errors[label])
        rows.append([label, s["mean"], s["p50"], s["p95"], s["p100"], s["n_failed"]])
    return rows


STAT_HEADER = ["estimator", "mean", "P50", "P95", "P100", "failed"]


def _grid_errors(mode: str, alpha: float, snr: float | None, runs: tuple[EstimatorRun, ...],
                 seed: int, workers: int | None, max_reflections: int | None = None,
                 window_s: float = TAU_RX_S) -> tuple[dict[str, np.ndarray], np.ndarray]:
    options = StudyOptions(mode=mode, seed=seed, workers=workers,  # type: ignore[arg-type]
                           max_reflections=max_reflections)
    scene = options.scene(alpha, window_s=window_s)
    receivers = paper_grid().xyz()
    truth = scene.distances_m(receivers)
    clean = scene.clean_windows(receivers)
    est = grid_estimates(scene, clean, runs, options, snr, full_scale_v(clean, [snr]), seed,
                         f"{mode} alpha={alpha:g} {snr if snr is not None else 'no noise'} dB")
    return {k: absolute_errors(v, truth) for k, v in est.items()}, receivers


def _montecarlo(runs: tuple[EstimatorRun, ...], seed: int) -> pd.DataFrame:
    """sigma and |bias| of each run at one receiver (alpha 0.9 room), beside the bounds."""
    scene = Scene("physical", 0.9)
    rx = np.array([MONTE_CARLO_RECEIVER])
    truth = float(scene.distances_m(rx)[0])
    clean = scene.clean_windows(rx)
    comp: PulseCompressor = scene.processing(runs).compressor()
    u, du = _analytic_with_derivative(replace(scene, max_reflections=0), rx)
    rng = np.random.default_rng(seed)
    rows = []
    for snr in (20.0, 10.0, 6.0, 3.0, 0.0):
        windows = add_noise(np.repeat(clean, MONTE_CARLO_DRAWS, axis=0), snr, rng)
        full_scale = full_scale_v(clean, [snr])
        windows = quantize(windows, 12, -full_scale, full_scale).volts
        est = estimate_distances(comp, windows, runs)
        known, unknown = delay_crlb_s(u, du, float(noise_sigma(clean, snr)[0, 0]))
        for label, values in est.items():
            ok = values[np.isfinite(values)]
            rows.append({"snr_db": snr, "estimator": label, "sigma_m": float(np.std(ok)),
                         "bias_m": abs(float(np.mean(ok)) - truth),
                         "p50_m": float(np.median(np.abs(ok - truth))),
                         "crlb_known_m": comp.sound_speed_mps * known,
                         "crlb_unknown_m": comp.sound_speed_mps * unknown})
    return pd.DataFrame(rows)


def _timing(runs: tuple[EstimatorRun, ...]) -> dict[str, float]:
    """Mean PC time per window of each run alone (one core), alpha 0.3 grid at 20 dB."""
    scene = Scene("physical", 0.3)
    receivers = paper_grid().xyz()[::20]
    comp = scene.processing(runs).compressor()
    windows = add_noise(scene.clean_windows(receivers), 20.0, np.random.default_rng(0))
    out = {}
    for run in runs:
        comp = comp.fresh()  # adaptive alone, not reusing the fits of the runs before it
        start = time.perf_counter()
        estimate_distances(comp, windows, (run,))
        out[run.label] = (time.perf_counter() - start) / len(windows) * 1e3
    return out


def write_report(out: Path, seed: int = 0, workers: int | None = None) -> Path:
    started = time.monotonic()
    doc = Report(out, FIGURES)
    options = StudyOptions(workers=workers)
    tuning_rooms = roomsets.draw_rooms(roomsets.TUNING_SEED, TUNING_ROOMS, RECEIVERS_PER_ROOM)
    tuned_table, best, scores = tune(tuning_rooms, options)
    runs = compared_runs(best)
    labels = [r.label for r in runs]
    new_labels = [r.label for r in runs if not r.estimator.paper]
    recommended = next(r.label for r in runs if r.estimator.id == RECOMMENDED)

    # --- the paper's room ---------------------------------------------------------------
    rooms: dict[tuple[str, float, float | None], dict[str, np.ndarray]] = {}
    receivers = paper_grid().xyz()
    for mode in ("physical", "paper"):
        for alpha in ALPHAS:
            rooms[(mode, alpha, 20.0)] = _grid_errors(mode, alpha, 20.0, runs, seed, workers)[0]
        for k, snr in enumerate(SWEEP_SNR_DB):
            if snr != 20.0:
                rooms[(mode, 0.3, snr)] = _grid_errors(mode, 0.3, snr, runs, seed + k + 1,
                                                       workers)[0]
    anechoic = _grid_errors("physical", 0.3, 20.0, runs, seed, workers, max_reflections=0)[0]
    signed_anechoic = {}
    scene = replace(Scene("physical", 0.3), max_reflections=0)
    rx = np.array([MONTE_CARLO_RECEIVER])
    clean = np.repeat(scene.clean_windows(rx), 200, axis=0)
    noisy = add_noise(clean, 20.0, np.random.default_rng(seed))
    truth = float(scene.distances_m(rx)[0])
    for label, values in estimate_distances(scene.processing(runs).compressor(), noisy,
                                            runs).items():
        signed_anechoic[label] = float(np.median(values) - truth)

    # --- evaluation rooms ----------------------------------------------------------------
    evaluation = {}
    for with_error in (True, False):
        eval_rooms = roomsets.draw_rooms(roomsets.EVALUATION_SEED, EVALUATION_ROOMS,
                                         RECEIVERS_PER_ROOM, temperature_error=with_error)
        for k, snr in enumerate(TUNING_SNR_DB):
            evaluation[(with_error, snr)] = room_set_errors(
                eval_rooms, runs, snr, 9000 + k,
                f"evaluation {snr:g} dB{' +-2 C' if with_error else ''}", options)
    long_scene = Scene("physical", 0.3, window_s=LONG_WINDOW_S)
    long_window = {snr: _grid_errors("physical", 0.3, snr, runs, seed, workers,
                                     window_s=LONG_WINDOW_S)[0] for snr in (20.0, 3.0)}
    bound_rows = []
    bounds: dict[tuple[float, float, float], float] = {}  # (window, SNR, span): fraction
    right_crest: dict[tuple[float, float], float] = {}  # (window, SNR): the recommended's
    sample = receivers[::BOUND_STRIDE]
    measured = {TAU_RX_S: {snr: rooms[("physical", 0.3, snr)] for snr in (20.0, 3.0)},
                LONG_WINDOW_S: long_window}
    for window_s, errors_by_snr in measured.items():
        for snr, errors in errors_by_snr.items():
            row: list[object] = [f"{window_s * 1e3:g} ms", f"{snr:g}"]
            for span in BOUND_SPANS_M:
                fraction, sigma = cycle_resolution_bound(
                    Scene("physical", 0.3, window_s=window_s), sample, snr, span)
                bounds[(window_s, snr, span)] = fraction
                row.append(f"{fraction:.2f} ({sigma * 1e3:.1f} mm)")
            crest = {k: float(np.mean(errors[k][::BOUND_STRIDE] < RIGHT_CREST_M))
                     for k in new_labels}
            right_crest[(window_s, snr)] = crest[recommended]
            row += [f"{crest[k]:.2f}" for k in new_labels]
            bound_rows.append(row)
    rec_run = next(r for r in runs if r.label == recommended)
    margin = {snr: rooms[("physical", 0.3, 20.0)][recommended] if snr == 20.0 else
              _grid_errors("physical", 0.3, snr, (rec_run,), seed + 50 + k, workers)[0][
                  recommended] for k, snr in enumerate(MARGIN_SNR_DB)}
    mc = _montecarlo(runs, seed)
    timing = _timing(runs)

    # --- the document ---------------------------------------------------------------------
    doc.add(f"""# Estimators beyond the paper

Generated by `labapp simulate estimators-report` (labapp {__version__}); every number below
is computed by that command. Physical mode (fractional delays, ISO 9613-1 air absorption, the
25..45 kHz receiver band-pass, 343.2 m/s at 20 C) with the 12-bit ADC unless a table says
otherwise; SNR is the window's (signal power of the noise-free window over noise power).
The recommended estimator is **`{RECOMMENDED}`**.

New estimators (`labapp/ranging/superres.py`, `dechirp.py`):

- `dechirp-phase`: stretch processing (window x conjugate chirp, one 2048-point FFT) gives the
  correlation envelope on a 4.9 cm grid; the first envelope peak at least
  `first_peak_fraction` of the highest is the first arrival; three parabolas on the exact
  (quadrature) envelope find its lobe top; the echo's carrier phase then moves it to the
  nearest carrier crest.
- `multipath`: up to K echoes, added greedily from the dechirped residual while each explains
  at least 0.2 % of the window's energy and `noise_gain` noise variances (read out of band),
  then one joint variable-projection least-squares fit of all delays; the earliest echo at
  least `first_path_fraction` of the strongest, then its carrier phase.
- `dechirp-pencil`: the dechirped window through an 11-tap complex band-pass (which removes
  the negative-frequency image), then a forward-backward matrix pencil: each path is one
  undamped exponential at the chirp rate times its delay, so echoes closer than the 0.45 m
  lobe separate; the earliest component at least `first_path_fraction` of the strongest,
  then its carrier phase.
- `adaptive`: `dechirp-pencil` where the window's SNR (estimated from its out-of-band
  spectrum) is at least `switch_snr_db`, `multipath` below it: the pencil resolves close
  echoes best and breaks up in noise, the fit is the more robust in noise.
""")
    doc.add(_targets_section(rooms, anechoic, signed_anechoic, recommended))
    doc.add(f"""## Tuning and evaluation sets

Parameters were chosen on **{TUNING_ROOMS} tuning rooms** (seed {roomsets.TUNING_SEED}) and
everything else is reported on **{EVALUATION_ROOMS} evaluation rooms** (seed
{roomsets.EVALUATION_SEED}), {RECEIVERS_PER_ROOM} receivers each. Each room: size
{roomsets.SIZE_RANGE_M[0]} x {roomsets.SIZE_RANGE_M[1]} x {roomsets.SIZE_RANGE_M[2]} m
(uniform), one uniform absorption in {roomsets.ALPHA_RANGE}, air at
{roomsets.TEMPERATURE_RANGE_C} C, the receiver's assumed temperature off by a uniform draw in
+-{roomsets.TEMPERATURE_ERROR_C:g} C, source at 0.8 m to 0.3 m below the ceiling, receivers
0.5..2.0 m high and {roomsets.DISTANCE_RANGE_M} m from the source, {roomsets.WALL_MARGIN_M} m
from the walls; 12-bit ADC and the band-pass. The paper's room (6 x 4 x 2.5 m, 600
microphones) is in neither set.

Tuning score, summed over {', '.join(f'{s:g}' for s in TUNING_SNR_DB)} dB: P50 / {TARGET_P50_M}
m + P95 / {TARGET_P95_M} m (the targets); `dechirp-pencil` is scored at 20 dB only, the regime
where `adaptive` uses it. Chosen parameters (the code's defaults are
{'the same' if all(p == type(p)() for p in best.values()) else '**different**'}):

""" + "\n".join(f"- `{i}`: {best[i]} (best score {scores[i]:.2f})" for i in scores.index)
            + f"\n\nLowest score: `{scores.index[0]}`; the code recommends `{RECOMMENDED}`.\n")
    doc.add(_tuning_table(tuned_table))
    doc.add("## Evaluation rooms\n")
    for with_error in (True, False):
        for snr in TUNING_SNR_DB:
            errors = evaluation[(with_error, snr)]
            doc.add(f"### {snr:g} dB, {'with' if with_error else 'without'} the +-2 C "
                    "temperature error\n")
            doc.add(md_table(STAT_HEADER, _stats_rows(errors, labels)))
    doc.save_figure(figures.cdf_figure({k: evaluation[(True, 20.0)][k] for k in labels},
                                  "evaluation rooms, 20 dB, +-2 C error"),
               "evaluation_cdf_20db", "Evaluation rooms at 20 dB with the temperature error.")
    doc.add(f"## The paper's room ({_microphones()} microphones), both modes\n")
    for mode in ("physical", "paper"):
        for alpha in ALPHAS:
            doc.add(f"### {mode} mode, alpha = {alpha:g}, 20 dB\n")
            doc.add(md_table(STAT_HEADER, _stats_rows(rooms[(mode, alpha, 20.0)], labels)))
        doc.add(f"### {mode} mode, alpha = 0.3, SNR sweep (P50 / P95, metres)\n")
        header = ["SNR dB", *labels]
        rows = [[f"{snr:g}", *[f"{summarize(rooms[(mode, 0.3, snr)][k])['p50']:.4f} / "
                               f"{summarize(rooms[(mode, 0.3, snr)][k])['p95']:.4f}"
                               for k in labels]] for snr in SWEEP_SNR_DB]
        doc.add(md_table(header, rows))
    for snr in (20.0, 3.0):
        doc.save_figure(figures.cdf_figure({k: rooms[("physical", 0.3, snr)][k] for k in labels},
                                      f"physical mode, alpha = 0.3, {snr:g} dB"),
                   f"paper_room_cdf_{snr:g}db", f"The paper's room, alpha 0.3, {snr:g} dB.")
    doc.save_figure(figures.heatmap_panels(
        {k: rooms[("physical", 0.3, 20.0)][k] for k in (PP, *new_labels)}, receivers[:, :2],
        "physical mode, alpha = 0.3, 20 dB", Scene("physical", 0.3).source_xyz),
        "paper_room_heatmaps_20db", "Absolute error per microphone, alpha 0.3, 20 dB.")
    doc.add(f"""## How often the right carrier crest can be chosen (Cramer-Rao)

Every new estimator ends with the carrier phase, exact once the right crest is chosen and a
whole period (about 11 mm) off otherwise; choosing it needs the unknown-phase delay to within
half a period. Below, for every {BOUND_STRIDE}th microphone of the paper's alpha 0.3 room, the
Cramer-Rao bound on that delay when the echoes within a span of the direct path are unknown
(delay and complex amplitude each; later echoes known; "all unknown": none known): the expected
fraction of microphones an efficient unbiased estimator would put on the right crest (median
sigma), beside the fraction each new estimator got within {RIGHT_CREST_M * 1e3:g} mm. A P50
of 5 mm needs more than half. Each unknown echo can only lower the fraction. The
{LONG_WINDOW_S * 1e3:g} ms rows are the same room with a receive window twice the paper's
(next section).
""")
    doc.add(md_table(["window", "SNR dB",
                      *[f"unknown within {s:g} m" if math.isfinite(s) else "all unknown"
                        for s in BOUND_SPANS_M],
                      *new_labels], bound_rows))
    doc.add(_margin_section(margin, recommended))
    doc.add(f"""## A {LONG_WINDOW_S * 1e3:g} ms receive window

The paper's room, alpha 0.3, physical mode, with the receiver sampling for
{LONG_WINDOW_S * 1e3:g} ms ({long_scene.window_samples} samples) instead of 1 ms, the window
again closing when the chirp ends: twice the awake time ({_energy_text()}) and twice the
in-window bandwidth ({abs(long_scene.chirp.rate_hz_per_s) * LONG_WINDOW_S / 1e3:.2f} kHz).
Every estimator parameter is unchanged (tuned on 1 ms windows).
""")
    for snr, errors in long_window.items():
        doc.add(f"### {LONG_WINDOW_S * 1e3:g} ms window, {snr:g} dB\n")
        doc.add(md_table(STAT_HEADER, _stats_rows(errors, labels)))
    doc.save_figure(figures.cdf_figure({k: long_window[20.0][k] for k in labels},
                                       f"{LONG_WINDOW_S * 1e3:g} ms window, alpha = 0.3, 20 dB"),
                    "long_window_cdf_20db",
                    f"The paper's room with a {LONG_WINDOW_S * 1e3:g} ms window, 20 dB.")
    doc.add(_montecarlo_section(mc, labels))
    doc.add(_cost_section(runs, timing))
    if "not met" in doc.parts[1]:  # the targets table
        doc.add(_limits_section(bounds, right_crest, _lowest_passing_snr(margin)))
    doc.add(f"\n---\nRun time: {time.monotonic() - started:.0f} s.\n")
    path = out / "estimators.md"
    path.write_text("\n".join(doc.parts))
    return path


def _microphones() -> int:
    return len(paper_grid().xyz())


def _verdict(ok: bool) -> str:
    return "met" if ok else "**not met**"


def _targets_section(rooms: dict, anechoic: dict[str, np.ndarray],
                     signed: dict[str, float], rec: str) -> str:
    s20 = summarize(rooms[("physical", 0.3, 20.0)][rec])
    s3 = summarize(rooms[("physical", 0.3, 3.0)][rec])
    rows = [
        ["alpha 0.3, 20 dB: P50 <= 0.005 m", f"{s20['p50']:.4f}", _verdict(s20["p50"] <= 0.005)],
        ["alpha 0.3, 20 dB: P95 <= 0.10 m", f"{s20['p95']:.4f}", _verdict(s20["p95"] <= 0.10)],
        ["alpha 0.3, 3 dB: P50 <= 0.03 m", f"{s3['p50']:.4f}", _verdict(s3["p50"] <= 0.03)],
        ["alpha 0.3, 3 dB: P95 <= 0.5 m", f"{s3['p95']:.4f}", _verdict(s3["p95"] <= 0.5)],
        ["anechoic, 20 dB: median error within 1 mm", f"{signed[rec] * 1e3:+.3f} mm",
         _verdict(abs(signed[rec]) <= 1e-3)],
    ]
    for alpha in (0.05, 0.9):
        mine = summarize(rooms[("physical", alpha, 20.0)][rec])["p95"]
        pp = summarize(rooms[("physical", alpha, 20.0)][PP])["p95"]
        rows.append([f"alpha {alpha:g}, 20 dB: P95 <= peak prominence", f"{mine:.4f} vs {pp:.4f}",
                     _verdict(mine <= pp)])
    for snr in SWEEP_SNR_DB:
        mine = summarize(rooms[("physical", 0.3, snr)][rec])["p95"]
        pp = summarize(rooms[("physical", 0.3, snr)][PP])["p95"]
        rows.append([f"alpha 0.3, {snr:g} dB: P95 <= peak prominence",
                     f"{mine:.4f} vs {pp:.4f}", _verdict(mine <= pp)])
    grid = summarize(anechoic[rec])
    return (f"## Targets (recommended `{rec}`, physical mode, the paper's room)\n\n"
            + md_table(["target", "measured", "verdict"], rows)
            + f"\n\nAnechoic grid ({_microphones()} microphones, 20 dB): P50 {grid['p50']:.5f} m, "
              f"P95 {grid['p95']:.5f} m. Median signed error at one receiver over 200 draws: "
            + ", ".join(f"`{k}` {v * 1e3:+.3f} mm" for k, v in signed.items()) + ".\n")


def _tuning_table(table: pd.DataFrame) -> str:
    rows = []
    for (estimator, params), row in table.iterrows():
        rows.append([estimator, params,
                     *[f"{row[('p50', s)]:.4f} / {row[('p95', s)]:.4f}" for s in TUNING_SNR_DB],
                     f"{row[('score', '')]:.2f}"])
    return md_table(["estimator", "parameters",
                     *[f"{s:g} dB P50 / P95" for s in TUNING_SNR_DB], "score"], rows)


def _montecarlo_section(mc: pd.DataFrame, labels: Sequence[str]) -> str:
    rows = []
    for snr, group in mc.groupby("snr_db", sort=False):
        g = group.set_index("estimator")
        rows.append([f"{snr:g}", f"{g['crlb_known_m'].iloc[0]:.5f}",
                     f"{g['crlb_unknown_m'].iloc[0]:.4f}",
                     *[f"{g.loc[k, 'sigma_m']:.4f} ({g.loc[k, 'bias_m']:.4f})" for k in labels]])
    return ("## Monte Carlo against the Cramer-Rao bounds\n\n"
            f"One receiver 1.553 m from the source in the alpha 0.9 room (the paper's Monte Carlo "
            f"case), 45..25 kHz chirp, {MONTE_CARLO_DRAWS} draws per SNR, 12-bit. Bounds for the "
            "direct path alone (simulate/crlb.py): known carrier phase and unknown phase. Cells: "
            "sigma (|bias|), metres.\n\n"
            + md_table(["SNR dB", "CRLB known phase", "CRLB unknown phase", *labels], rows))


def _cost_section(runs: Sequence[EstimatorRun], timing: dict[str, float]) -> str:
    from labapp.config import RangingConfig

    comp = PulseCompressor.from_config(RangingConfig.paper())
    base = runs[0].estimator.cost(comp, runs[0].params).macs
    rows = []
    for run in runs:
        c = run.estimator.cost(comp, run.params)
        rows.append([run.label, f"{c.macs:,}", f"{c.macs / base:.3f}", f"{c.memory_bytes:,}",
                     c.dominant, f"{timing[run.label]:.2f}"])
    return ("## On-node cost per 196-sample window\n\n"
            "Counted from the loops (labapp/ranging/cost.py; `labapp estimators --json` prints "
            "the same): real multiply-accumulates, working memory, the dominant operation; the "
            "paper's correlation is the direct form, 196 x 5881. PC time: mean per window of each "
            "estimator run alone, on one core of this machine (numpy, not the node).\n\n"
            + md_table(["estimator", "MACs", "vs correlation", "memory bytes", "dominant",
                        "PC ms/window"], rows))


def _meets_20db_targets(errors: np.ndarray) -> bool:
    s = summarize(errors)
    return s["p50"] <= TARGET_P50_M and s["p95"] <= TARGET_P95_M


def _lowest_passing_snr(margin: dict[float, np.ndarray]) -> float | None:
    return next((snr for snr, e in margin.items() if _meets_20db_targets(e)), None)


def _margin_section(margin: dict[float, np.ndarray], recommended: str) -> str:
    """How much more SNR the 1 ms window needs for the 20 dB targets."""
    rows = []
    for snr, errors in margin.items():
        s = summarize(errors)
        rows.append([f"{snr:g}", f"{s['p50']:.4f}", f"{s['p95']:.4f}",
                     f"{np.mean(errors < RIGHT_CREST_M):.2f}",
                     _verdict(_meets_20db_targets(errors))])
    return (f"## SNR the 1 ms window needs\n\n`{recommended}` in the paper's room (alpha 0.3, "
            f"{_microphones()} microphones, physical mode, 1 ms) just above 20 dB, the ADC "
            "range set for each SNR as in the targets table: the 20 dB targets (P50 <= "
            f"{TARGET_P50_M} m, P95 <= {TARGET_P95_M} m) against the SNR, and the fraction on "
            "the right crest.\n\n"
            + md_table(["SNR dB", "P50", "P95", "right crest", "20 dB targets"], rows))


def _energy_text() -> str:
    """What the longer window costs the node, from the paper's prototype budget (labapp power)."""
    short, long = PowerBudget(awake_s=TAU_RX_S), PowerBudget(awake_s=LONG_WINDOW_S)
    return (f"with the paper's prototype power budget at one measurement per second, "
            f"{long.energy_per_measurement_j * 1e6:.1f} instead of "
            f"{short.energy_per_measurement_j * 1e6:.1f} uJ per measurement, "
            f"{long.battery_life_years:.1f} instead of {short.battery_life_years:.1f} years "
            "on a CR2032")


def _limits_section(bounds: dict[tuple[float, float, float], float],
                    right_crest: dict[tuple[float, float], float],
                    passing_snr: float | None) -> str:
    short, long, every = TAU_RX_S, LONG_WINDOW_S, math.inf
    margin = (f"The same 1 ms window meets both 20 dB targets from {passing_snr:g} dB (its "
              f"table above), {passing_snr - 20.0:g} dB more than the targets allow."
              if passing_snr is not None else
              f"The same window misses them up to {MARGIN_SNR_DB[-1]:g} dB too.")
    return f"""## Where the targets are missed, and why

The errors of the new estimators cluster at whole carrier periods (the CDF steps at 11 and
23 mm): cycle slips. The carrier phase is exact once the crest is right (sub-millimetre in
the anechoic room), but choosing the crest needs the delay to half a period from the
in-window bandwidth (667 Hz), and about 75 image paths reach each window of the alpha 0.3
room, many within the 0.45 m lobe. The Cramer-Rao table above measures what one 1 ms window
holds at 20 dB: an efficient unbiased estimator would choose the right crest for
{bounds[(short, 20.0, 3.0)]:.2f} of the microphones with the echoes within 3 m of the
direct path unknown, and {bounds[(short, 20.0, every)]:.2f} with every echo unknown; the
recommended estimator does so for {right_crest[(short, 20.0)]:.2f}, and a P50 of 5 mm needs
more than half.
Tried and dropped while building these: more echoes in the greedy fit (8, 12, 20: worse, the
fit starts to explain noise), Hann or Tukey tapers in the fit, known phase for every path, a
search over neighbouring crests with the reflections refitted for each, a non-negative sparse
fit on a delay grid, a time-domain least-squares refit of the pencil's components (it
undid the pencil's gain), a noise-aware pencil order, Cadzow denoising, a narrow band-pass
around the first arrival before the pencil, and GCC-PHAT whitening before the paper's
pickers (far worse: a window holds about 667 Hz of each path, so whitening the 20 kHz band
mostly lifts noise). What meets the target is more signal per measurement: with a
{long * 1e3:g} ms window (its section above; {_energy_text()}) the bound with
every echo unknown is {bounds[(long, 20.0, every)]:.2f}, and the unchanged recommended
estimator chooses the right crest for {right_crest[(long, 20.0)]:.2f}. {margin} A second
window at another chirp time, or a calibration of the early reflections per receiver
position, would be the other ways.
"""
