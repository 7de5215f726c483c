"""Error statistics as the paper reports them: mean, P50, P95, P100 and the CDF.

Percentiles use the 'hazen' rule, p-th value at rank n p / 100 + 1/2 (MATLAB's prctile), so
our P-values and the paper's are computed alike. Failed estimates (NaN) are counted in n_failed
and keep the CDF below 1: they are never silently dropped.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

STAT_COLUMNS = ["mean", "p50", "p95", "p100", "n", "n_failed"]


def absolute_errors(estimates_m: np.ndarray, true_m: np.ndarray) -> np.ndarray:
    return np.abs(np.asarray(estimates_m, dtype=float) - np.asarray(true_m, dtype=float))


def summarize(errors_m: np.ndarray) -> dict[str, float | int]:
    errors = np.asarray(errors_m, dtype=float).ravel()
    valid = errors[np.isfinite(errors)]
    row: dict[str, float | int] = {"n": int(valid.size), "n_failed": int(errors.size - valid.size)}
    if valid.size:
        p50, p95, p100 = np.percentile(valid, [50, 95, 100], method="hazen")
        row.update(mean=float(valid.mean()), p50=float(p50), p95=float(p95), p100=float(p100))
    else:
        row.update(mean=np.nan, p50=np.nan, p95=np.nan, p100=np.nan)
    return row


def error_table(estimates_m: Mapping[str, np.ndarray], true_m: np.ndarray) -> pd.DataFrame:
    """One row per estimator label: mean, P50, P95, P100 of |estimate - truth|, n, n_failed."""
    rows = {label: summarize(absolute_errors(est, true_m)) for label, est in estimates_m.items()}
    table = pd.DataFrame.from_dict(rows, orient="index", columns=STAT_COLUMNS)
    table.index.name = "estimator"
    return table


def cdf_points(errors_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sorted finite errors and their cumulative fraction of all estimates (failed included)."""
    errors = np.asarray(errors_m, dtype=float).ravel()
    valid = np.sort(errors[np.isfinite(errors)])
    return valid, np.arange(1, valid.size + 1) / max(errors.size, 1)
