"""Error statistics as the paper reports them: mean, P50, P95, P100 and the CDF.

Percentiles use the 'hazen' rule, p-th value at rank n p / 100 + 1/2 (MATLAB's prctile), so
our P-values and the paper's are computed alike. Failed estimates (NaN) are counted in n_failed
and keep the CDF below 1: they are never silently dropped.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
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
    import pandas as pd  # imported here: `labapp estimators` and `info` start without it

    rows = {label: summarize(absolute_errors(est, true_m)) for label, est in estimates_m.items()}
    table = pd.DataFrame.from_dict(rows, orient="index", columns=STAT_COLUMNS)
    table.index.name = "estimator"
    return table


def cdf_points(errors_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sorted finite errors and their cumulative fraction of all estimates (failed included)."""
    errors = np.asarray(errors_m, dtype=float).ravel()
    valid = np.sort(errors[np.isfinite(errors)])
    return valid, np.arange(1, valid.size + 1) / max(errors.size, 1)


def epanechnikov_kde(samples: np.ndarray, grid: np.ndarray,
                     bandwidth: float | None = None) -> np.ndarray:
    """Kernel density with the Epanechnikov kernel, as MATLAB's ksdensity (the paper's plot).

    The kernel is scaled to unit variance, 3 / (4 sqrt 5) (1 - z^2 / 5) on |z| < sqrt 5, so the
    default bandwidth, ksdensity's normal-reference rule sigma (4 / 3n)^(1/5) with sigma from
    the median absolute deviation (robust to cycle-slip side peaks), fits it.
    """
    x = np.asarray(samples, dtype=float).ravel()
    if bandwidth is None:
        sigma = np.median(np.abs(x - np.median(x))) / 0.6745
        bandwidth = float(sigma * (4.0 / (3.0 * x.size)) ** 0.2) or 1e-6
    z = (np.asarray(grid, dtype=float)[:, None] - x[None, :]) / bandwidth
    kernel = np.where(z * z < 5.0, 0.75 / np.sqrt(5.0) * (1.0 - z * z / 5.0), 0.0)
    return kernel.sum(axis=1) / (x.size * bandwidth)
