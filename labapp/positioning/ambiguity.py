"""Carrier-phase ranges made whole, as GNSS carrier-phase positioning does.

A carrier-phase estimator reads the echo's phase: its range is right to a fraction of a
millimetre modulo one carrier period (a crest, c / f with f the chirp's frequency where the
window heard it, about 1 cm), and off by a whole number of crests when its envelope-level
step picked the wrong one. Each range is then r_j + k_j lambda_j with unknown integers k_j;
with more ranges than unknowns only some integer sets agree with one position. The search
runs over positions instead of integers (the ambiguity function method): at each position p
of a grid around the float fix, every range's integer is the one nearest |p - a_j|, and the
cost is the sum of the squared wrapped residuals over sigma_fine^2 (capped per range, so one
corrupt range costs a fixed amount) plus a soft-L1 term pulling to the ranges themselves at
sigma_coarse (the envelope-level error). The best local minima are refined by least squares
with their integers; the fix is accepted when the second-best integer set costs at least
RATIO_MIN times the best (the ratio test of GNSS), else it is flagged ambiguous.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import minimum_filter

from labapp.ranging.compression import CompressorLayout

RATIO_MIN = 2.0  # the second-best integer set must cost this many times the best
FINE_CAP = 25.0  # a range's wrapped residual costs at most (5 sigma)^2
CANDIDATES = 6  # local minima of the grid refined by least squares
GRID_PER_CREST = 8  # grid steps per carrier period
GAUSS_NEWTON_STEPS = 4  # refinement steps from a grid point (it starts a step away)
RADIUS_SIGMAS = 6.0  # the grid reaches this many coarse sigmas from the float fix
SCALE_SEARCH_CRESTS = 3.0  # the scale search's positions reach this many crests


@dataclass(frozen=True)
class Crests:
    """The carrier period (m, in the ranges' units) of an echo heard at a range: the chirp's
    frequency at the window's middle minus the time of flight (as the carrier-phase step
    reads it, ranging.dechirp.samples_per_cycle)."""

    f_start_hz: float
    rate_hz_per_s: float
    mid_window_s: float
    sound_speed_mps: float

    @classmethod
    def from_layout(cls, layout: CompressorLayout) -> Crests:
        mid = layout.wake_delay_s + 0.5 * (layout.n_rx - 1) / layout.fs_hz
        return cls(layout.chirp.f_start_hz, layout.chirp.rate_hz_per_s, mid,
                   layout.sound_speed_mps)

    def spacing_m(self, ranges_m: np.ndarray) -> np.ndarray:
        c = self.sound_speed_mps
        t = self.mid_window_s - np.asarray(ranges_m, dtype=float) / c
        return c / (self.f_start_hz + self.rate_hz_per_s * t)


def wrap(x: np.ndarray, period: np.ndarray) -> np.ndarray:
    """x minus the nearest whole number of periods: in [-period/2, period/2]."""
    return x - period * np.round(x / period)


@dataclass(frozen=True)
class Sigmas:
    """The two range errors the cost weighs: within a crest (fine) and of the envelope-level
    pick (coarse), both in metres."""

    fine: float
    coarse: float


@dataclass(frozen=True)
class Resolution:
    """The whole ranges: the crests added to each range (NaN where not measured), the fix's
    horizontal position, the ratio of the second-best to the best cost, and whether it passed
    the ratio test."""

    crests: np.ndarray
    xy: np.ndarray
    ratio: float
    fixed: bool


def _cost(xy: np.ndarray, anchors: np.ndarray, ranges: np.ndarray, crest: np.ndarray,
          z: float, sigmas: Sigmas) -> np.ndarray:
    """The cost at positions xy (G, 2)."""
    p = np.column_stack([xy, np.full(len(xy), z)])
    rho = np.linalg.norm(p[:, None, :] - anchors[None, :, :], axis=2)
    fine = np.minimum((wrap(rho - ranges, crest) / sigmas.fine) ** 2, FINE_CAP)
    e = (rho - ranges) / sigmas.coarse
    return fine.sum(axis=1) + (2.0 * (np.sqrt(1.0 + e * e) - 1.0)).sum(axis=1)


def _grid(start_xy: np.ndarray, crest: np.ndarray, sigmas: Sigmas,
          half_m: float | None = None) -> np.ndarray:
    """The search positions (G, 2): a square around start_xy, GRID_PER_CREST steps per
    crest, reaching half_m (default RADIUS_SIGMAS coarse sigmas, at least two crests)."""
    step = float(crest.min()) / GRID_PER_CREST
    half = max(RADIUS_SIGMAS * sigmas.coarse, 2.0 * float(crest.max())) if half_m is None \
        else half_m
    g = np.arange(-half, half + step / 2, step)
    gx, gy = np.meshgrid(g, g)
    return np.asarray(start_xy, dtype=float)[:2] + np.column_stack([gx.ravel(), gy.ravel()])


def _refine(xy: np.ndarray, anchors: np.ndarray, ranges: np.ndarray, crest: np.ndarray,
            z: float) -> tuple[np.ndarray, np.ndarray]:
    """The integers nearest position xy, and the least-squares position with them
    (Gauss-Newton from xy, a grid step from the optimum: a few steps converge)."""
    rho = np.linalg.norm(anchors - np.append(xy, z), axis=1)
    k = np.round((rho - ranges) / crest)
    whole = ranges + k * crest
    for _ in range(GAUSS_NEWTON_STEPS):
        diff = np.append(xy, z) - anchors
        rho = np.linalg.norm(diff, axis=1)
        xy = xy + np.linalg.lstsq(diff[:, :2] / rho[:, None], whole - rho, rcond=None)[0]
    return k, xy


def resolve(anchors: np.ndarray, ranges: np.ndarray, crest_m: np.ndarray, z: float,
            start_xy: np.ndarray, sigmas: Sigmas) -> Resolution:
    """The integer crests of ranges (n,) to anchors (n, 3) from a receiver at height z, searched
    around the float fix start_xy; NaN ranges are left out."""
    ok = np.isfinite(ranges)
    a, r, lam = anchors[ok], ranges[ok], crest_m[ok]
    grid = _grid(start_xy, lam, sigmas)
    side = round(np.sqrt(len(grid)))
    cost = _cost(grid, a, r, lam, z, sigmas).reshape(side, side)
    minima = np.flatnonzero(cost == minimum_filter(cost, size=3, mode="nearest"))
    best_first = minima[np.argsort(cost.ravel()[minima])][:CANDIDATES]
    found: dict[tuple[int, ...], tuple[float, np.ndarray]] = {}
    for m in best_first:
        k, xy = _refine(grid[m], a, r, lam, z)
        key = tuple(int(v) for v in k)
        c = float(_cost(xy[None], a, r, lam, z, sigmas)[0])
        if key not in found or c < found[key][0]:
            found[key] = (c, xy)
    ranked = sorted(found.items(), key=lambda item: item[1][0])
    (key, (best, xy)) = ranked[0]
    ratio = ranked[1][1][0] / max(best, 1e-12) if len(ranked) > 1 else float("inf")
    crests = np.full(ranges.size, np.nan)
    crests[ok] = key
    return Resolution(crests, xy, ratio, ratio >= RATIO_MIN)


def best_cost(anchors: np.ndarray, ranges: np.ndarray, crest_m: np.ndarray, z: float,
              start_xy: np.ndarray, sigmas: Sigmas, half_m: float | None = None) -> float:
    """The lowest cost on the search grid of resolve (its first step alone)."""
    ok = np.isfinite(ranges)
    return float(_cost(_grid(start_xy, crest_m[ok], sigmas, half_m), anchors[ok], ranges[ok],
                       crest_m[ok], z, sigmas).min())


def search_scale(anchors: np.ndarray, ranges: np.ndarray, crest_m: np.ndarray,
                 z: np.ndarray, start_xy: np.ndarray, sigmas: Sigmas,
                 scales: np.ndarray) -> float:
    """The range scale (of those given) at which the points' ranges (m, n) are made whole
    at the lowest total cost: a wrong scale stretches every range by its length, which no
    set of integers undoes, while crest slips of the envelope-level step (mostly late, by
    echoes) would bias a fit of the ranges themselves. The minimum is as narrow as the
    within-crest sigma over the range, so the scales must be that finely spaced; each
    point's positions are searched SCALE_SEARCH_CRESTS crests around its start."""
    half = SCALE_SEARCH_CRESTS * float(np.nanmax(crest_m))
    total = [sum(best_cost(anchors, s * r, s * lam, float(h), xy, sigmas, s * half)
                 for r, lam, h, xy in zip(ranges, crest_m, z, start_xy, strict=True))
             for s in scales]
    return float(scales[int(np.argmin(total))])
