"""Every point of a grid located from its ranges to the same speakers, with one sound speed.

A carrier-phase estimator's ranges are first made whole (positioning.ambiguity): each point's
integer crests are searched from its float fix, and a fix that passes the ratio test is
located from the whole ranges; one that does not keeps its float fix and is counted as
ambiguous.

The speed of sound is one for the whole room. When it is solved (solve_scale), each point
first gives its own range scale (its ranges and the scale fitted together) and their median
starts the room's; the points are then located at that scale, dropping outlier ranges, and
one joint robust fit of every point's position and the one scale, over the ranges kept,
gives the room's scale; every point is finally located again at it. A wrong temperature
then costs nothing, and no point's noise bends its own scale.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from labapp.positioning.ambiguity import Crests, Sigmas, resolve, search_scale, wrap
from labapp.positioning.gdop import robust_sigma
from labapp.positioning.solver import locate, minimum_ranges
from labapp.ranging.stats import STAT_COLUMNS, summarize

Advance = Callable[[int, int], None]
MIN_F_SCALE_M = 0.001  # the robust loss's scale never below 1 mm
SCALE_POINTS = 30  # points the room's scale is searched on
SCALE_SPAN = 0.005  # the scale is searched +-0.5 % (+-3 C) around the first estimate
PHASE_SIGMA_CRESTS = 0.1  # ranges whose wrapped error is this many crests or less carry phase
MIN_FINE_SIGMA_M = 3e-4  # the within-crest sigma never below 0.3 mm (see phase_of)


@dataclass(frozen=True)
class Phase:
    """How an estimator's ranges are made whole: the crest spacing and the two sigmas."""

    crests: Crests
    sigmas: Sigmas


@dataclass(frozen=True)
class Survey:
    """Fixes of m points: xyz (m, 3) (NaN where not located), the range scale applied to
    every range, the anchors each fix dropped as outliers, and the ranges it used."""

    xyz: np.ndarray
    scale: float
    dropped: tuple[tuple[int, ...], ...]
    used: np.ndarray  # (m, n) ranges each fix used
    ranges: np.ndarray  # (m, n) the ranges located, whole where resolved (before the scale)
    resolved: np.ndarray  # (m,) the crests were resolved (ratio test passed)

    @property
    def ok(self) -> np.ndarray:
        return np.isfinite(self.xyz).all(axis=1)


def _heights(z: np.ndarray | None, m: int) -> list[float | None]:
    return [None] * m if z is None else [float(v) for v in z]


def initial_scale(anchors: np.ndarray, ranges: np.ndarray, z: np.ndarray | None,
                  f_scale: float, room: np.ndarray | None = None) -> float:
    """The median over the points of each point's own range scale (NaN if no point has
    dimensions + 2 ranges)."""
    ranges = np.atleast_2d(ranges)
    scales = [fix.scale for fix in (locate(anchors, r, h, f_scale, solve_scale=True, room=room)
                                    for r, h in zip(ranges, _heights(z, len(ranges)),
                                                    strict=True)) if fix.ok]
    return float(np.median(scales)) if scales else float("nan")


def _fine(f_scale: float, phase: Phase | None) -> float:
    """The robust loss's scale for whole ranges: the within-crest sigma (at least 1 mm)."""
    return f_scale if phase is None else max(phase.sigmas.fine, MIN_F_SCALE_M)


def fixes(anchors: np.ndarray, ranges: np.ndarray, z: np.ndarray | None, f_scale: float,
          scale: float = 1.0, advance: Advance | None = None,
          phase: Phase | None = None, room: np.ndarray | None = None) -> Survey:
    """Each point located from its ranges (m, n) times `scale` (NaN: not measured), made
    whole first when `phase` is given, inside the room when its size is given."""
    ranges = np.atleast_2d(np.asarray(ranges, dtype=float))
    m = len(ranges)
    xyz = np.full((m, 3), np.nan)
    used = np.zeros(ranges.shape, dtype=bool)
    whole = ranges.copy()
    resolved = np.zeros(m, dtype=bool)
    fine = _fine(f_scale, phase)
    dropped = []
    for i, h in enumerate(_heights(z, m)):
        fix = locate(anchors, ranges[i], h, f_scale, scale=scale, room=room)  # the float fix
        if phase is not None and h is not None and fix.ok:  # 2-D: the search is horizontal
            crest = phase.crests.spacing_m(ranges[i])
            res = resolve(anchors, ranges[i] * scale, crest * scale, h, fix.xyz[:2],
                          phase.sigmas)
            if res.fixed:  # located again from the whole ranges
                whole[i], resolved[i] = ranges[i] + res.crests * crest, True
                fix = locate(anchors, whole[i], h, fine, scale=scale, room=room)
        if fix.ok:
            xyz[i], used[i] = fix.xyz, fix.used
        dropped.append(fix.dropped)
        if advance is not None:
            advance(i + 1, m)
    return Survey(xyz, scale, tuple(dropped), used, whole, resolved)


def joint_scale(anchors: np.ndarray, start: Survey, z: np.ndarray | None,
                f_scale: float) -> float:
    """The one range scale of a robust fit of every located point's position and that scale
    together, over the ranges `start` kept (whole ones only, when some were resolved; a
    sparse Jacobian: each residual depends on its point and the scale)."""
    dims = 2 if z is not None else 3
    points = start.ok & (start.resolved if start.resolved.any() else True)
    ranges = start.ranges
    rows = [(i, j) for i in np.flatnonzero(points) for j in np.flatnonzero(start.used[i])]
    if not rows:
        return start.scale
    pts = np.array(sorted({i for i, _ in rows}))
    slot = {int(i): k for k, i in enumerate(pts)}
    ri = np.array([slot[int(i)] for i, _ in rows])
    aj = np.array([j for _, j in rows])
    r = ranges[[i for i, _ in rows], aj]
    a = anchors[aj]
    heights = None if z is None else np.asarray(z, dtype=float)[pts][ri]

    def residuals(v: np.ndarray) -> np.ndarray:
        p = v[:-1].reshape(len(pts), dims)[ri]
        if heights is not None:
            p = np.column_stack([p, heights])
        return v[-1] * r - np.linalg.norm(a - p, axis=1)

    sparsity = lil_matrix((len(rows), len(pts) * dims + 1), dtype=int)
    for k, p in enumerate(ri):
        sparsity[k, p * dims:(p + 1) * dims] = 1
    sparsity[:, -1] = 1
    x0 = np.append(start.xyz[pts, :dims].ravel(), start.scale)
    fit = least_squares(residuals, x0, jac_sparsity=sparsity, loss="soft_l1",
                        f_scale=f_scale, method="trf", x_scale="jac")
    return float(fit.x[-1])


def solve_points(anchors: np.ndarray, ranges: np.ndarray, z: np.ndarray | None,
                 f_scale: float, solve_scale: bool = False, scale: float = 1.0,
                 advance: Advance | None = None, phase: Phase | None = None,
                 room: np.ndarray | None = None) -> Survey:
    """ranges (m, n): point i to anchor j (NaN: not measured); z (m,): the known heights
    (2-D fixes), None for 3-D. solve_scale: the room's scale is solved, starting from
    `scale` (NaN or 1.0: from initial_scale); else the ranges are multiplied by `scale`.
    phase: the ranges are made whole first (a carrier-phase estimator's). advance(done,
    total) follows the points (it may raise to stop the work)."""
    ranges = np.atleast_2d(np.asarray(ranges, dtype=float))
    if not solve_scale:
        return fixes(anchors, ranges, z, f_scale, scale, advance, phase, room)
    m = len(ranges)

    def stage(k: int) -> Advance | None:
        return None if advance is None else (lambda done, _: advance(k * m + done, 2 * m))

    if not np.isfinite(scale) or scale == 1.0:
        scale = initial_scale(anchors, ranges, z, f_scale, room)
    if not np.isfinite(scale):
        dims = 2 if z is not None else 3
        raise ValueError(f"the sound speed needs at least {minimum_ranges(dims, True)} "
                         "ranges at one point")
    start = fixes(anchors, ranges, z, f_scale, scale, stage(0), phase, room)
    return fixes(anchors, ranges, z, f_scale, joint_scale(anchors, start, z,
                                                          _fine(f_scale, phase)),
                 stage(1), phase, room)


def horizontal_errors(estimated: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """|(x, y) - (x, y)_true| per point, NaN where a point was not located."""
    d = np.asarray(estimated, dtype=float)[:, :2] - np.asarray(truth, dtype=float)[:, :2]
    return np.hypot(d[:, 0], d[:, 1])


def f_scale_of(range_errors_m: np.ndarray) -> float:
    """The robust loss's scale: the range errors' sigma (from their MAD), at least 1 mm."""
    sigma = robust_sigma(range_errors_m)
    return max(sigma, MIN_F_SCALE_M) if np.isfinite(sigma) else MIN_F_SCALE_M


@dataclass(frozen=True)
class Located:
    """One estimator's fixes: per point (median of its windows) and per window."""

    label: str
    point: Survey
    windows: list[Survey]
    range_sigma_m: float
    phase: Phase | None = None  # how its ranges were made whole (None: they were not)


def phase_of(crests: Crests | None, ranges: np.ndarray, errors_m: np.ndarray,
             coarse_m: float) -> Phase | None:
    """The phase model of ranges whose errors (against the true distances, at the scale
    applied) sit within PHASE_SIGMA_CRESTS of a whole crest; None for others (an estimator
    without a carrier-phase step) or without crests. The within-crest sigma is at least
    MIN_FINE_SIGMA_M: measured on few ranges (a 15-point mock session: 0.12..0.15 mm) it
    misses the echoes' phase errors, and the ratio test then passed integer sets 85 mm off;
    the simulation's 600 ranges measure about 0.2 mm."""
    if crests is None:
        return None
    spacing = crests.spacing_m(ranges)
    fine = robust_sigma(wrap(errors_m, spacing))
    if not np.isfinite(fine) or fine > PHASE_SIGMA_CRESTS * np.nanmedian(spacing):
        return None
    return Phase(crests, Sigmas(max(fine, MIN_FINE_SIGMA_M), coarse_m))


def _phase_scale(crests: Crests, fused: np.ndarray, truth_m: np.ndarray, scale: float
                 ) -> float:
    """The scale within +-1 % of `scale` at which the ranges sit closest to whole crests of
    the true distances: where the estimator's phase error is measured when the room's scale
    is unknown (a wrong scale would smear every wrapped error; the fixes never use it)."""
    spacing = crests.spacing_m(fused)
    scales = scale * (1.0 + np.linspace(-0.01, 0.01, 401))
    spread = [robust_sigma(wrap(fused * s - truth_m, spacing * s)) for s in scales]
    return float(scales[int(np.nanargmin(spread))])


def _searched_scale(anchors: np.ndarray, fused: np.ndarray, z: np.ndarray, scale: float,
                    f_scale: float, phase: Phase, room: np.ndarray | None) -> float:
    """The room's scale searched within SCALE_SPAN of `scale` (ambiguity.search_scale) on up
    to SCALE_POINTS of the points, in steps of the within-crest sigma over the longest range
    (the width of the minimum)."""
    start = fixes(anchors, fused, z, f_scale, scale, room=room)
    pts = np.flatnonzero(start.ok)
    pts = pts[np.unique(np.linspace(0, len(pts) - 1, min(SCALE_POINTS, len(pts))).astype(int))]
    step = phase.sigmas.fine / float(np.nanmax(fused[pts]))
    scales = scale * (1.0 + np.arange(-SCALE_SPAN, SCALE_SPAN + step / 2, step))
    return search_scale(anchors, fused[pts], phase.crests.spacing_m(fused[pts]), z[pts],
                        start.xyz[pts, :2], phase.sigmas, scales)


def locate_all(ranges: np.ndarray, truth_m: np.ndarray, anchors: np.ndarray,
               z: np.ndarray | None, solve_scale: bool, label: str,
               advance: Advance | None = None, crests: Crests | None = None,
               room: np.ndarray | None = None) -> Located:
    """ranges (points, anchors, windows), NaN where not measured: fixes per point (the
    median of its windows' ranges to each anchor) and per window (the anchors' r-th windows
    together), the robust loss scaled by the estimator's range sigma against the true
    distances truth_m (points, anchors), taken at the solved scale. crests: carrier-phase
    ranges are made whole (phase_of says which; when the scale is solved, whether they are is
    measured at _phase_scale, a property of the estimator, not the room's scale, which is
    solved from the ranges alone: searched where the ranges are made whole best, then fitted
    jointly; the sigmas are then measured at the searched scale, as at the given one). room:
    the room's size (m): every fix stays inside it."""
    with warnings.catch_warnings():  # an anchor whose windows all failed: NaN, left out
        warnings.simplefilter("ignore", RuntimeWarning)
        fused = np.nanmedian(ranges, axis=2)
    scale = 1.0
    if solve_scale:
        scale = initial_scale(anchors, fused, z, f_scale_of(fused - truth_m), room)
    f_scale = f_scale_of(fused * scale - truth_m)
    at = 1.0 if crests is None or not solve_scale else _phase_scale(crests, fused, truth_m,
                                                                    scale)
    phase = phase_of(crests, fused, fused * at - truth_m, f_scale)
    if solve_scale and phase is not None and z is not None:
        scale = _searched_scale(anchors, fused, z, scale, f_scale, phase, room)
        f_scale = f_scale_of(fused * scale - truth_m)
        phase = phase_of(crests, fused, fused * scale - truth_m, f_scale)
    point = solve_points(anchors, fused, z, f_scale, solve_scale, scale, advance, phase, room)
    windows = [solve_points(anchors, ranges[:, :, r], z, f_scale, scale=point.scale,
                            phase=phase, room=room) for r in range(ranges.shape[2])]
    return Located(label, point, windows,
                   robust_sigma(ranges * point.scale - truth_m[:, :, None]), phase)


def summary(loc: Located, truth_xyz: np.ndarray, hdop: np.ndarray) -> dict[str, float | int]:
    """P50, P95, P100 (hazen, as the range statistics) of the horizontal error per point, n
    and n_failed, the same over single windows, the range sigma and the prediction: the
    median over the points of HDOP x range sigma (an RMS), outliers dropped, the points whose
    crests were resolved, and the scale."""
    row = summarize(horizontal_errors(loc.point.xyz, truth_xyz))
    win = summarize(np.concatenate([horizontal_errors(w.xyz, truth_xyz) for w in loc.windows]))
    finite = np.isfinite(hdop)
    return {**{k: row[k] for k in STAT_COLUMNS}, "window_p50": win["p50"],
            "window_p95": win["p95"], "range_sigma": loc.range_sigma_m,
            "predicted_rms": float(np.median(hdop[finite]) * loc.range_sigma_m)
            if finite.any() else float("inf"),
            "outliers_dropped": sum(len(d) for d in loc.point.dropped),
            "resolved": int(loc.point.resolved.sum()), "scale": loc.point.scale}
