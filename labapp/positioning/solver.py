"""Robust multilateration: a receiver's position from its ranges to known speakers.

Each range is the sound speed assumed times a time of flight, so a wrong temperature scales
every range alike: with enough ranges (dimensions + 2) the scale s = c_true / c_assumed is
solved with the position. The fit is scipy's least_squares with a robust loss (soft_l1,
f_scale the estimator's typical range error); a range whose residual stays above
OUTLIER_K x f_scale is dropped when the others, one fewer, still over-determine the fix: the
leave-one-out fit with the smallest largest residual names it, and it is dropped only if
that fit then explains every remaining range within the same bound. With the room's size
the position is bounded to the room: a fix behind a wall (a mirror of the true one, found
when a dropped range left the others ambiguous) is no answer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

OUTLIER_K = 5.0  # a range residual above this many f_scale is an outlier


@dataclass(frozen=True)
class Fix:
    """One solved position: xyz (z the known height in 2-D), the range scale, which ranges
    were used, their residuals (m), and ok=False when too few ranges were finite."""

    xyz: np.ndarray
    scale: float
    used: np.ndarray
    residuals: np.ndarray
    ok: bool
    dropped: tuple[int, ...] = ()  # finite ranges left out as outliers


def minimum_ranges(dims: int, solve_scale: bool) -> int:
    """Ranges that determine a fix uniquely: dims + 1 (a 2-D fix from two circles is
    ambiguous), one more with the scale."""
    return dims + 1 + int(solve_scale)


def _initial(anchors: np.ndarray, ranges: np.ndarray, z: float | None) -> np.ndarray:
    """The linear least-squares fix (|p|^2 as an extra unknown), else the anchors' centroid."""
    if z is None:
        a, rho2 = anchors, ranges ** 2
    else:
        a, rho2 = anchors[:, :2], ranges ** 2 - (anchors[:, 2] - z) ** 2
    design = np.column_stack([-2 * a, np.ones(len(a))])
    target = rho2 - (a ** 2).sum(axis=1)
    if len(a) >= design.shape[1] and np.linalg.matrix_rank(design) == design.shape[1]:
        guess = np.linalg.lstsq(design, target, rcond=None)[0][:-1]
        if np.all(np.isfinite(guess)):
            return guess
    return a.mean(axis=0)


def _solve(anchors: np.ndarray, ranges: np.ndarray, z: float | None, f_scale: float,
           scale: float | None, room: np.ndarray | None = None
           ) -> tuple[np.ndarray, float, np.ndarray]:
    """Position (and scale when `scale` is None) by robust least squares, inside the room
    (0 .. room_m per axis) when it is given; residuals in m."""
    dims = 3 if z is None else 2

    def point(p: np.ndarray) -> np.ndarray:
        return p if z is None else np.append(p, z)

    def residuals(v: np.ndarray) -> np.ndarray:
        s = v[dims] if scale is None else scale
        return s * ranges - np.linalg.norm(anchors - point(v[:dims]), axis=1)

    x0 = _initial(anchors, ranges * (scale or 1.0), z)
    lower, upper = np.full(dims, -np.inf), np.full(dims, np.inf)
    if room is not None:
        lower, upper = np.zeros(dims), np.asarray(room, dtype=float)[:dims]
        x0 = np.clip(x0, lower + 1e-6 * upper, upper * (1 - 1e-6))  # strictly inside
    if scale is None:
        x0 = np.append(x0, 1.0)
        lower, upper = np.append(lower, -np.inf), np.append(upper, np.inf)
    fit = least_squares(residuals, x0, loss="soft_l1", f_scale=f_scale, method="trf",
                        bounds=(lower, upper))
    if room is not None and fit.active_mask[:dims].any():
        # pinned to a wall: the start lay on the mirror's side of the speakers; the room's
        # centre starts the fit on the side the room is on
        centre = np.append((lower + upper)[:dims] / 2, x0[dims:])
        other = least_squares(residuals, centre, loss="soft_l1", f_scale=f_scale,
                              method="trf", bounds=(lower, upper))
        fit = other if other.cost < fit.cost else fit
    s = float(fit.x[dims]) if scale is None else scale
    return point(fit.x[:dims]), s, residuals(fit.x)


def locate(anchors: np.ndarray, ranges: np.ndarray, z: float | None = None,
           f_scale: float = 0.01, solve_scale: bool = False, scale: float = 1.0,
           room: np.ndarray | None = None) -> Fix:
    """The position from ranges (m) to anchors (n, 3); z: the known height (a 2-D fix),
    None for 3-D. solve_scale: the range scale is solved too, else `scale` multiplies the
    ranges. room: the room's size (m), the fix stays inside it. Non-finite ranges (failed
    estimates) are left out."""
    anchors = np.asarray(anchors, dtype=float).reshape(-1, 3)
    ranges = np.asarray(ranges, dtype=float).ravel()
    used = np.isfinite(ranges)
    dims = 3 if z is None else 2
    need = minimum_ranges(dims, solve_scale)
    fixed = None if solve_scale else scale
    if used.sum() < need:
        return Fix(np.full(3, np.nan), np.nan, used, np.full(ranges.size, np.nan), False)
    xyz, s, res = _solve(anchors[used], ranges[used], z, f_scale, fixed, room)
    while np.abs(res).max() > OUTLIER_K * f_scale and used.sum() - 1 >= need:
        best = None
        for k in np.flatnonzero(used):
            keep = used.copy()
            keep[k] = False
            trial = _solve(anchors[keep], ranges[keep], z, f_scale, fixed, room)
            if best is None or np.abs(trial[2]).max() < np.abs(best[1][2]).max():
                best = (keep, trial)
        assert best is not None
        if np.abs(best[1][2]).max() > OUTLIER_K * f_scale:
            break  # no single range explains the misfit: keep them all
        used, (xyz, s, res) = best
    all_res = np.full(ranges.size, np.nan)
    all_res[used] = res
    outliers = tuple(int(i) for i in np.flatnonzero(np.isfinite(ranges) & ~used))
    return Fix(xyz, s, used, all_res, True, outliers)
