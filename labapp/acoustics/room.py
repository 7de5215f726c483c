"""Image-source model of a shoebox room (Allen and Berkley), vectorised over receivers.

Per axis the images sit at (1 - 2p) s + 2 n L (p in {0, 1}, n integer) and have met the wall at
0 |n - p| times and the wall at L |n| times; each hit scales the pressure by sqrt(1 - alpha) of
that wall. Instead of a reflection order we keep every image whose path length can reach the
receive window, so nothing that can be heard is left out and nothing that cannot is computed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from labapp.config import ConfigError

WALLS = ("x0", "x1", "y0", "y1", "z0", "z1")


class GeometryError(ConfigError):
    """A room, source or receiver that does not make sense (the message says what)."""


@dataclass(frozen=True)
class ShoeboxRoom:
    """A rectangular room; absorption is the energy absorption of each wall, in WALLS order."""

    size_m: tuple[float, float, float]
    absorption: tuple[float, float, float, float, float, float]

    def __post_init__(self) -> None:
        for axis, length in zip("xyz", self.size_m, strict=True):
            if not (math.isfinite(length) and length > 0):
                raise GeometryError(f"room.size_m {axis} = {length!r} is not allowed: "
                                    "it must be a positive length in metres.")
        for wall, alpha in zip(WALLS, self.absorption, strict=True):
            if not (math.isfinite(alpha) and 0.0 <= alpha < 1.0):
                raise GeometryError(f"room absorption {wall} = {alpha!r} is not allowed: "
                                    "it must be in [0, 1).")

    @classmethod
    def uniform(cls, size_m: tuple[float, float, float], alpha: float) -> ShoeboxRoom:
        return cls(tuple(size_m), (alpha,) * 6)  # type: ignore[arg-type]

    @property
    def reflection(self) -> np.ndarray:
        """Pressure reflection coefficient sqrt(1 - alpha) per wall."""
        return np.sqrt(1.0 - np.asarray(self.absorption))

    def check_inside(self, name: str, points: np.ndarray) -> None:
        pts = np.atleast_2d(points)
        size = np.asarray(self.size_m)
        outside = ~np.all((pts > 0) & (pts < size), axis=1)
        if np.any(outside):
            bad = pts[np.argmax(outside)]
            raise GeometryError(
                f"{name} at ({bad[0]:g}, {bad[1]:g}, {bad[2]:g}) m is not allowed: it must lie "
                f"inside the room (0..{size[0]:g}, 0..{size[1]:g}, 0..{size[2]:g}) m."
            )


@dataclass(frozen=True)
class Paths:
    """Propagation paths per receiver, padded to a common count (padding has zero gain).

    length_m, gain: (n_receivers, n_paths); gain is the wall reflections times 1/(4 pi d).
    departure: unit vectors (n_receivers, n_paths, 3) leaving the real source, for directivity.
    reflections: wall hits per path (n_receivers, n_paths).
    """

    length_m: np.ndarray
    gain: np.ndarray
    departure: np.ndarray
    reflections: np.ndarray


def _axis_images(source: float, length: float, reach_m: float) -> tuple[np.ndarray, ...]:
    n_max = math.ceil(reach_m / (2 * length)) + 1
    n = np.arange(-n_max, n_max + 1)
    p = np.array([0, 1])
    nn, pp = np.meshgrid(n, p, indexing="ij")
    nn, pp = nn.ravel(), pp.ravel()
    coord = (1 - 2 * pp) * source + 2 * nn * length
    return coord, np.abs(nn - pp), np.abs(nn), 1 - 2 * pp


def image_sources(room: ShoeboxRoom, source: np.ndarray, receivers: np.ndarray,
                  max_path_m: float, min_path_m: float = 0.0,
                  max_reflections: int | None = None) -> Paths:
    """Every image path with min_path_m <= length <= max_path_m, for each receiver.

    max_reflections caps the reflection order: only to study what a capped tool would give.
    """
    source = np.asarray(source, dtype=float)
    receivers = np.atleast_2d(np.asarray(receivers, dtype=float))
    room.check_inside("source", source)
    room.check_inside("receiver", receivers)
    axes = [_axis_images(source[a], room.size_m[a], max_path_m + room.size_m[a])
            for a in range(3)]
    grids = [np.meshgrid(*(ax[k] for ax in axes), indexing="ij") for k in range(4)]
    coord = np.stack([g.ravel() for g in grids[0]], axis=1)            # (M, 3)
    hits_lo = np.stack([g.ravel() for g in grids[1]], axis=1)          # (M, 3)
    hits_hi = np.stack([g.ravel() for g in grids[2]], axis=1)
    flip = np.stack([g.ravel() for g in grids[3]], axis=1)
    beta = room.reflection
    wall_gain = np.prod(beta[0::2] ** hits_lo * beta[1::2] ** hits_hi, axis=1)
    n_hits = hits_lo.sum(axis=1) + hits_hi.sum(axis=1)
    # drop images that no receiver can hear
    lo_corner, hi_corner = receivers.min(axis=0), receivers.max(axis=0)
    nearest = np.clip(coord, lo_corner, hi_corner)
    reachable = np.linalg.norm(coord - nearest, axis=1) <= max_path_m
    if max_reflections is not None:
        reachable &= n_hits <= max_reflections
    coord, wall_gain, n_hits, flip = coord[reachable], wall_gain[reachable], n_hits[reachable], \
        flip[reachable]
    vec = receivers[:, None, :] - coord[None, :, :]                    # (R, M, 3)
    dist = np.linalg.norm(vec, axis=2)
    audible = (dist <= max_path_m) & (dist >= min_path_m)
    n_paths = max(int(audible.sum(axis=1).max()), 1)
    order = np.argsort(np.where(audible, dist, np.inf), axis=1, kind="stable")[:, :n_paths]
    keep = np.take_along_axis(audible, order, axis=1)
    length = np.take_along_axis(dist, order, axis=1)
    gain = np.where(keep, wall_gain[order] / (4 * np.pi * np.where(keep, length, 1.0)), 0.0)
    arrival = np.take_along_axis(vec, order[:, :, None], axis=1) / np.maximum(length, 1e-12)[
        :, :, None]
    departure = arrival * flip[order]
    return Paths(np.where(keep, length, 0.0), gain, departure, np.where(keep, n_hits[order], 0))
