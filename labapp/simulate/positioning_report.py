"""docs/positioning.md: the positioning targets in simulation, measured, with their figures.

One command writes it (`labapp simulate positioning --report`): the paper's room (alpha
0.3), four speakers on the walls, 20 dB, the receiver's band-pass known, the paper's grid
area at 0.2 m pitch (150 points, 3 windows each per speaker), with the paper's 1 ms window
and a 2 ms one, and the assumed temperature 2 C off with and without solving the sound speed.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pandas as pd

from labapp.geometry import Grid
from labapp.simulate.positioning import PositioningOptions, positioning_study
from labapp.simulate.report import md_table
from labapp.simulate.studies import StudyOptions, StudyResult

REPORT_GRID = Grid.rectangle((3.0, 2.0), 0.2, 15, 10, 1.0)  # the paper's grid area, 0.2 m
FIGURES = "figures/positioning"
TARGET_P50_M, TARGET_P95_M, TARGET_SOUND_SPEED_M = 0.005, 0.10, 0.001
CASES = (  # (name, window s, temperature error C, solve the sound speed)
    ("1 ms window (the paper's)", 0.001, 0.0, False),
    ("2 ms window", 0.002, 0.0, False),
    ("2 ms, assumed +2 C, c not solved", 0.002, 2.0, False),
    ("2 ms, assumed +2 C, --solve-sound-speed", 0.002, 2.0, True),
    ("2 ms, assumed -2 C, --solve-sound-speed", 0.002, -2.0, True),
)
MAIN = 1  # the case whose figures the document shows


def _mm(v: float | None) -> str:
    return "failed" if v is None or not math.isfinite(v) else f"{v * 1e3:.1f}"


def _rows(table: pd.DataFrame) -> list[list[object]]:
    """The statistics as table cells, counts as whole numbers."""
    counts = ("n", "n_failed", "outliers_dropped")
    return [[label, *(int(row[c]) if c in counts else float(row[c]) for c in table.columns)]
            for label, row in table.iterrows()]


def write_report(out: Path, options: StudyOptions) -> tuple[Path, StudyResult]:
    """Run the cases, write out/positioning.md and out/figures/positioning/*.png."""
    from labapp.report import figures

    options = replace(options, grid=REPORT_GRID, mode="physical")
    results = [positioning_study(options, PositioningOptions(
        window_s=w, temperature_error_c=dt, solve_sound_speed=solve))
        for _, w, dt, solve in CASES]
    main = results[MAIN]
    (out / FIGURES).mkdir(parents=True, exist_ok=True)
    names = {}
    for name, build in main.figures.items():
        short = name.removeprefix("positioning_")
        figures.save(build(), out / FIGURES / short)
        names[short] = f"{FIGURES}/{short}.png"
    rec = next(iter(main.data["estimators"]))
    rows = []
    for (name, *_), r in zip(CASES, results, strict=True):
        st = r.data["estimators"][rec]
        c = r.data["sound_speed_mps"]
        rows.append(f"| {name} | {_mm(st['p50'])} | {_mm(st['p95'])} | {_mm(st['p100'])} | "
                    f"{st['n_failed']} | {c:.2f} |")
    base, solved = (results[MAIN].data["estimators"][rec]["p50"],
                    [results[k].data["estimators"][rec]["p50"] for k in (3, 4)])
    main_st = main.data["estimators"][rec]
    within = float((main.tables["positioning_points"][f"{rec}_error_m"] <= TARGET_P50_M).mean())
    verdict = [
        f"- P50 <= 5 mm: {_mm(main_st['p50'])} mm with the 2 ms window "
        f"({'met' if main_st['p50'] <= TARGET_P50_M else 'not met'}); with the paper's 1 ms "
        f"window {_mm(results[0].data['estimators'][rec]['p50'])} mm "
        f"({'met' if results[0].data['estimators'][rec]['p50'] <= TARGET_P50_M else 'not met'}). "
        f"{100 * within:.0f} % of the points are within 5 mm: the median sits close to the "
        "edge where a range takes the neighbouring carrier crest (about 9 mm), so another "
        "seed or speaker layout can put it above.",
        f"- P95 <= 0.10 m: {_mm(main_st['p95'])} mm "
        f"({'met' if main_st['p95'] <= TARGET_P95_M else 'not met'}).",
        "- +-2 C with --solve-sound-speed within 1 mm of the right temperature's P50: "
        + ", ".join(f"{_mm(v)} mm vs {_mm(base)} mm" for v in solved) + " ("
        + ("met" if all(abs(v - base) <= TARGET_SOUND_SPEED_M for v in solved) else "not met")
        + ").",
    ]
    table = main.tables["positioning_statistics"]
    speakers = ", ".join(f"({x:g}, {y:g}, {z:g})" for x, y, z in main.data["speakers"])
    text = f"""# Positioning

From ranges to positions: every grid point located from its ranges to several speakers by
robust non-linear least squares (`labapp/positioning/`), in simulation here, and from
recorded sessions with `labapp locate`. Regenerate this page and its figures with

```bash
labapp simulate positioning --report        # writes docs/positioning.md, docs/{FIGURES}/
```

## Set-up

Physical mode, the paper's room (6 x 4 x 2.5 m, alpha = 0.3), four speakers at {speakers} m
(0.4 m off the walls, 1.0 .. 1.5 m high), window SNR 20 dB, the receiver's band-pass known
to the correlation, 12-bit node ADC; the paper's grid area (x 3.0 .. 5.8, y 2.0 .. 3.8 m at
1 m height) at 0.2 m pitch: {len(REPORT_GRID.points)} points, {main.data['repeats']} windows per
point and speaker (seed {options.seed}). Heights are known, so fixes are 2-D. Per
estimator, each point's range to each speaker is the median of its windows, the position is
`scipy.optimize.least_squares` with the soft-L1 loss (f_scale: the estimator's range sigma,
1.4826 x its median absolute deviation, at least 1 mm), and a range whose residual exceeds
5 f_scale is dropped when the leave-one-out fit explains the other ranges within that bound
and they still over-determine the fix (`outliers_dropped`). `--solve-sound-speed` fits one
range scale for the room: the median of the points' own scales, then one joint robust fit
of every position and the scale over the ranges kept. The prediction `predicted_rms` is the
median over the points of HDOP x the estimator's range sigma.

## Targets

{chr(10).join(verdict)}

The recommended estimator (`{rec}`), P-values of the horizontal error in mm:

| case | P50 | P95 | P100 | failed | sound speed used (m/s) |
| --- | --- | --- | --- | --- | --- |
{chr(10).join(rows)}

The true sound speed is {main.data['true_sound_speed_mps']:.2f} m/s (20 C, 50 % RH).

## Every estimator (2 ms window, right temperature), metres

{md_table(['estimator', *table.columns], _rows(table))}

`window_p50`/`window_p95`: fixes from single windows (the speakers' r-th windows together)
instead of the median of three.

## Figures

Horizontal position error per point (log colour scale from 1 mm), with the speakers:

![position error]({names['heatmaps']})

CDF of the horizontal error:

![CDF]({names['cdf']})

HDOP at the grid's height: the horizontal error per metre of range error, for choosing where
to mount the speakers (`labapp simulate positioning --speakers X Y Z ...` draws it for any):

![HDOP]({names['gdop']})

## From recorded sessions: `labapp locate`

Record the grid once per speaker position (or once with `[[extra_speakers]]` in the set-up:
the mock plays them in turn and each capture records the speaker it heard), then

```bash
labapp locate s1.labapp s2.labapp s3.labapp s4.labapp \\
    [--estimators IDS] [--solve-sound-speed] [--out DIR] [--json]
```

Points are matched across sessions by position within 1 mm; a point missing from a session is
located from the others when enough ranges remain. Written into DIR: `locate_points.csv`
(per estimator, point and fix: `window` is `median` for the fix from the median of the
windows, else the window number; the fix, its horizontal error, the ranges used and the
sessions whose range was dropped as an outlier), `locate_statistics.csv`, `locate_heatmaps.png`,
`locate_cdf.png` and `locate_gdop.png`. `--json` prints
`{{"estimators": {{id: {{"p50", "p95", "p100", "n", "n_failed", ...}}}}, "sound_speed_mps": ...}}`.
It works on imported bundles alike (`labapp import`, docs/formats.md). Each point's range is
the median of its windows: the coherent fusion of replay (labapp/ranging/fusion.py) groups
the windows by point only, which would mix the speakers of a multi-speaker session.

## Choosing where to mount the speakers

`labapp simulate positioning --speakers X Y Z X Y Z ... [--grid X0 Y0 Z PITCH COLS ROWS]
[--room LX LY LZ] [--alpha A] [--snr DB] [--window-ms MS] [--out DIR] [--json]` runs the same
chain in the simulator for any speakers and grid (default: these four speakers, the paper's
600-point grid, the 1 ms window) and writes the same figures, the HDOP map among them.

## Notes

- The prediction `predicted_rms` (HDOP x the range sigma from the median absolute deviation)
  describes the fixes whose ranges took the right crest: it is close to the P50, not to the
  mean or the P95, which come from ranges a carrier period or an echo off (the outliers the
  solver drops when the other ranges over-determine the fix, and cannot drop otherwise).

- With the paper's 1 ms window the recommended estimator's range error at 20 dB is about a
  carrier period (docs/estimators.md), and so is the position error; the 2 ms window is what
  brings the median below the target.
- Speakers closer to a wall or the ceiling than about 0.3 m put an early reflection inside
  the correlation lobe and biased the ranges by several centimetres in trials of this study;
  the HDOP map does not show that, so keep them away from the surfaces.
"""
    path = out / "positioning.md"
    path.write_text(text, encoding="utf-8")
    return path, main
