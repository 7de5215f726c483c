"""The peak finding of the paper's estimators, for a batch of profiles at the cost of the work.

`find_peaks(row, distance=d)` and its prominences are what `peak-prominence` and `delta-peak`
ask for, once or twice per window: the checks scipy.signal.find_peaks makes on every call
cost more than the peak finding itself. `peaks` runs the very C loops find_peaks runs (its
local maxima, distance and prominence steps), in the same order, so its result is
find_peaks' (tests/test_peaks.py compares them).

`peak_envelopes` is MATLAB's envelope(x, span, 'peak') for many rows: scipy's not-a-knot
CubicSpline through each row's knots, built and evaluated with CubicSpline's own arithmetic
(the same expressions, the same LAPACK tridiagonal solver, PPoly's evaluation order), with
the elementwise steps done for all rows at once. Rows with fewer than four knots, which
CubicSpline treats as special cases, go through CubicSpline itself.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import sys
from collections.abc import Sequence
from functools import cache
from types import ModuleType

import numpy as np

_LOOPS = "scipy.signal._peak_finding_utils"


@cache
def _peak_loops() -> ModuleType:
    """scipy.signal's compiled peak-finding loops (the module find_peaks calls).

    Importing them by name first runs scipy.signal's __init__, which imports every filter
    design and scipy.stats: 0.5-0.9 s here, longer than a replay of the paper's estimators
    spends on a session's windows. The extension itself needs only numpy, so it is loaded
    from its file in scipy.signal's folder (and registered under its own name, so a later
    `import scipy.signal` uses this very module); the plain import is the fallback, whenever
    that file is not found or fails to load (an ImportError or OSError from the loader: a
    scipy laid out otherwise, a file that will not load)."""
    if _LOOPS in sys.modules:
        return sys.modules[_LOOPS]
    try:
        return _load_beside_scipy_signal()
    except (ImportError, OSError):
        sys.modules.pop(_LOOPS, None)  # a module that failed half-way is not left registered
        return importlib.import_module(_LOOPS)


def _load_beside_scipy_signal() -> ModuleType:
    """The loops' extension loaded from its file in scipy.signal's folder (ImportError where
    there is none)."""
    package = importlib.util.find_spec("scipy.signal")  # imports scipy only, not scipy.signal
    folders = package.submodule_search_locations if package else None
    for folder in folders or ():
        finder = importlib.machinery.FileFinder(folder, (
            importlib.machinery.ExtensionFileLoader, importlib.machinery.EXTENSION_SUFFIXES))
        spec = finder.find_spec(_LOOPS)
        if spec is not None and spec.loader is not None:
            module = importlib.util.module_from_spec(spec)
            sys.modules[_LOOPS] = module
            spec.loader.exec_module(module)
            return module
    raise ImportError(f"no {_LOOPS} extension in scipy.signal's folder")


def local_maxima(row: np.ndarray) -> np.ndarray:
    """find_peaks' first step: the row's local maxima (the middle of a flat top)."""
    return _peak_loops()._local_maxima_1d(np.asarray(row, order="C", dtype=np.float64))[0]


def peaks(row: np.ndarray, distance: int, prominences: bool = False,
          maxima: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """find_peaks(row, distance=distance)[0], and with prominences=True the peaks'
    prominences too (find_peaks(..., prominence=0.0)[1]['prominences']: none is dropped).
    maxima: the row's local_maxima, where they are already known."""
    loops = _peak_loops()
    x = np.asarray(row, order="C", dtype=np.float64)
    found = loops._local_maxima_1d(x)[0] if maxima is None else maxima
    found = found[loops._select_by_peak_distance(found, x[found], float(distance))]
    if not prominences:
        return found, None
    return found, loops._peak_prominences(x, found, -1)[0]


def peak_envelopes(rows: np.ndarray, knots: Sequence[np.ndarray]) -> np.ndarray:
    """CubicSpline(knots[i], rows[i, knots[i]])(np.arange(L)) for every row i (rows (n, L);
    each knots[i] strictly increasing integer positions in 0 .. L - 1, at least two)."""
    from scipy.interpolate import CubicSpline

    n, length = rows.shape
    out = np.empty((n, length))
    # CubicSpline's special cases (2 or 3 knots) and its errors (non-finite values) are its own
    regular = [i for i in range(n) if knots[i].size >= 4 and np.isfinite(rows[i, knots[i]]).all()]
    for i in sorted(set(range(n)) - set(regular)):
        out[i] = CubicSpline(knots[i], rows[i, knots[i]])(np.arange(length))
    if regular:
        out[regular] = _not_a_knot(rows[regular], [knots[i] for i in regular], length)
    return out


def _not_a_knot(rows: np.ndarray, knots: Sequence[np.ndarray], length: int) -> np.ndarray:
    """The regular case (four knots or more) of CubicSpline.__init__ (bc 'not-a-knot' at both
    ends), CubicHermiteSpline.__init__ and PPoly.__call__, on all rows' knots concatenated:
    every step is elementwise except the tridiagonal solve, which is LAPACK's dgtsv per row,
    as solve_banded calls it."""
    from scipy.linalg import LinAlgError
    from scipy.linalg.lapack import dgtsv

    sizes = np.array([k.size for k in knots])
    start = np.concatenate(([0], np.cumsum(sizes)[:-1]))  # each row's first knot
    last = start + sizes - 1
    x = np.concatenate(knots).astype(np.float64)
    y = np.concatenate([r[k] for r, k in zip(rows, knots, strict=True)]).astype(np.float64)
    # per interval j (knot j to j + 1 of the same row): dx, slope; the step from one row's
    # last knot to the next row's first is no interval (its values are never read)
    dx = np.diff(x)
    dx[last[:-1]] = 1.0
    slope = np.diff(y) / dx

    # The banded system A s = b (CubicSpline: diagonal, upper, lower, right-hand side).
    diag, upper, lower, rhs = (np.empty(x.size) for _ in range(4))
    mid = np.ones(x.size, dtype=bool)
    mid[start] = mid[last] = False
    m = np.flatnonzero(mid)  # knot i has intervals i - 1 and i
    diag[m] = 2 * (dx[m - 1] + dx[m])
    upper[m] = dx[m - 1]  # A[0, i + 1] = dx[i - 1]: the upper diagonal in row i
    lower[m] = dx[m]  # A[-1, i - 1] = dx[i]: the lower diagonal in row i
    rhs[m] = 3 * (dx[m] * slope[m - 1] + dx[m - 1] * slope[m])
    s0, e0 = start, last
    d = x[s0 + 2] - x[s0]
    diag[s0] = dx[s0 + 1]
    upper[s0] = d
    rhs[s0] = ((dx[s0] + 2 * d) * dx[s0 + 1] * slope[s0] + dx[s0] ** 2 * slope[s0 + 1]) / d
    d = x[e0] - x[e0 - 2]
    diag[e0] = dx[e0 - 2]
    lower[e0] = d
    rhs[e0] = ((dx[e0 - 1] ** 2 * slope[e0 - 2] + (2 * d + dx[e0 - 1]) * dx[e0 - 2]
                * slope[e0 - 1]) / d)
    # CubicSpline's A[0, 1:] (du) is upper[i] for rows 0..n-2 of the system, written one
    # column to the right; A[2, :-1] (dl) is lower[i] for rows 1..n-1, one column left. The
    # rows' systems are solved as one block-diagonal system: with the couplings between
    # blocks zero, dgtsv's elimination and pivoting within each block are what they are
    # alone (a zero multiplier changes no bit), so it is the per-row solve in one call.
    du, dl = upper[:-1].copy(), lower[1:].copy()
    du[last[:-1]] = 0.0
    dl[last[:-1]] = 0.0
    _, _, _, sol, info = dgtsv(dl, diag, du, rhs.reshape(-1, 1), True, True, True, True)
    if info > 0:
        raise LinAlgError("singular matrix")
    s = sol[:, 0]

    # CubicHermiteSpline: the coefficients of every interval
    t = (s[:-1] + s[1:] - 2 * slope) / dx
    c0, c1, c2, c3 = t / dx, (slope - s[:-1]) / dx - t, s[:-1], y[:-1]

    # PPoly.__call__: the interval holding each point (the row's first one before its second
    # knot, its last one from its second-last knot on), then its polynomial at s = x - x_left
    # evaluated as scipy's evaluate_poly1 does: ((c3 + c2 s) + c1 s^2) + c0 s^3. The knots
    # are whole lags, so interval j holds the points x[j] .. x[j + 1] - 1: np.repeat of the
    # intervals' values gives what indexing them at searchsorted's indices would, at a
    # fraction of its cost (row by row: a row's temporaries stay in cache, all rows' would
    # not).
    at = np.arange(length, dtype=np.float64)
    out = np.empty((len(knots), length))
    per_interval = np.stack([x[:-1], c3, c2, c1, c0])
    for r, (a, b) in enumerate(zip(start, last, strict=True)):
        bounds = x[a:b + 1].astype(np.intp)
        bounds[0], bounds[-1] = 0, length
        left, k3, k2, k1, k0 = np.repeat(per_interval[:, a:b], np.diff(bounds), axis=1)
        z = at - left
        z2 = z * z
        out[r] = ((k3 + k2 * z) + k1 * z2) + k0 * (z2 * z)
    return out
