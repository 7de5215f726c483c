"""Dilution of precision: how the speakers' geometry turns a range error into a position error.

For ranges to anchors a_i from p, the Jacobian rows are the unit vectors (p - a_i) / |p - a_i|
(their x, y parts for a 2-D fix at a known height), with a column of ranges when the range
scale is solved too. With range errors of sigma, independent, the position covariance is
sigma^2 (H^T H)^-1: GDOP = sqrt(trace) over the position block, HDOP over x and y alone, so
the predicted horizontal RMS error is HDOP x sigma.
"""

from __future__ import annotations

import numpy as np


def dop(points: np.ndarray, anchors: np.ndarray, dims: int = 2,
        solve_scale: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(GDOP, HDOP) at each point (m, 3) for anchors (n, 3); inf where the geometry cannot
    fix a position (too few anchors, or all in line)."""
    points = np.atleast_2d(np.asarray(points, dtype=float))
    anchors = np.asarray(anchors, dtype=float).reshape(-1, 3)
    diff = points[:, None, :] - anchors[None, :, :]
    dist = np.linalg.norm(diff, axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):  # a point on an anchor: no fix
        h = diff[:, :, :dims] / dist[:, :, None]
    if solve_scale:
        h = np.concatenate([h, -dist[:, :, None]], axis=2)
    normal = np.einsum("mni,mnj->mij", h, h)
    gdop = np.full(len(points), np.inf)
    hdop = np.full(len(points), np.inf)
    n_unknowns = h.shape[2]
    ok = np.isfinite(normal).all(axis=(1, 2))
    ok[ok] = np.linalg.matrix_rank(normal[ok]) == n_unknowns
    if ok.any():
        cov = np.linalg.inv(normal[ok])
        diag = np.diagonal(cov, axis1=1, axis2=2)
        gdop[ok] = np.sqrt(diag[:, :dims].sum(axis=1))
        hdop[ok] = np.sqrt(diag[:, :2].sum(axis=1))
    return gdop, hdop


def robust_sigma(range_errors_m: np.ndarray) -> float:
    """The range error's standard deviation from its median absolute deviation (outliers,
    such as a wrong crest or a failed estimate, do not inflate it)."""
    e = np.asarray(range_errors_m, dtype=float)
    e = e[np.isfinite(e)]
    if e.size == 0:
        return float("nan")
    return float(1.4826 * np.median(np.abs(e - np.median(e))))
