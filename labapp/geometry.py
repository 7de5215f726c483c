"""Measurement geometry: the room, the speakers and the grid of microphone positions."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from labapp.config import ConfigError
from labapp.infiles import read_bounded, too_large

Order = Literal["row-wise", "serpentine"]


@dataclass(frozen=True)
class Point:
    """One grid position; index is stable for the session (the store's key)."""

    index: int
    x: float
    y: float
    z: float
    label: str = ""

    @property
    def xyz(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.z)


def _finite_vector(name: str, values: object, n: int = 3) -> tuple[float, ...]:
    try:
        vec = tuple(float(v) for v in values)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        vec = ()
    if len(vec) != n or not all(math.isfinite(v) for v in vec):
        raise ConfigError(f"{name} = {values!r} is not allowed: give {n} finite numbers (m).",
                          field=name, value=values, allowed=f"{n} finite numbers")
    return vec


@dataclass(frozen=True)
class Speaker:
    position_m: tuple[float, float, float]
    aim: tuple[float, float, float] = (0.0, 0.0, 1.0)
    directivity: Literal["omni", "quasi-omni", "tweeter"] = "quasi-omni"

    def __post_init__(self) -> None:
        _finite_vector("speaker.position_m", self.position_m)
        aim = _finite_vector("speaker.aim", self.aim)
        if not any(aim):
            raise ConfigError("speaker.aim = (0, 0, 0) is not allowed: give a direction.",
                              field="speaker.aim", value=self.aim, allowed="a direction")
        if self.directivity not in ("omni", "quasi-omni", "tweeter"):
            raise ConfigError(f"speaker.directivity = {self.directivity!r} is not allowed: "
                              "it must be 'omni', 'quasi-omni' or 'tweeter'.",
                              field="speaker.directivity", value=self.directivity,
                              allowed=("omni", "quasi-omni", "tweeter"))


@dataclass(frozen=True)
class Grid:
    """Microphone positions: every (x, y) of two coordinate lists at height z, or a point list."""

    points: tuple[Point, ...]
    order: Order = "serpentine"

    def __post_init__(self) -> None:
        if not self.points:
            raise ConfigError("grid has no points: give x_m and y_m, a rectangle or a CSV.",
                              field="grid.x_m", value=(), allowed="at least one point")
        if self.order not in ("row-wise", "serpentine"):
            raise ConfigError(f"grid.order = {self.order!r} is not allowed: it must be "
                              "'row-wise' or 'serpentine'.", field="grid.order",
                              value=self.order, allowed=("row-wise", "serpentine"))

    @classmethod
    def from_axes(cls, x_m: list[float], y_m: list[float], z_m: float,
                  order: Order = "serpentine") -> Grid:
        """Rows along y (in the order given), columns along x; indices row-major."""
        pts = [Point(r * len(x_m) + c, float(x), float(y), float(z_m), f"r{r}c{c}")
               for r, y in enumerate(y_m) for c, x in enumerate(x_m)]
        return cls(tuple(pts), order)

    @classmethod
    def rectangle(cls, origin_m: tuple[float, float], pitch_m: float, columns: int, rows: int,
                  z_m: float, order: Order = "serpentine") -> Grid:
        if not (columns >= 1 and rows >= 1 and math.isfinite(pitch_m) and pitch_m > 0):
            raise ConfigError(f"grid = {columns} x {rows} at pitch {pitch_m} m is not allowed: "
                              "it needs at least one column and row and a pitch > 0.",
                              field="grid.pitch_m", value=(columns, rows, pitch_m),
                              allowed="columns, rows >= 1 and pitch_m > 0")
        xs = [origin_m[0] + pitch_m * c for c in range(columns)]
        ys = [origin_m[1] + pitch_m * r for r in range(rows)]
        return cls.from_axes(xs, ys, z_m, order)

    @classmethod
    def from_csv(cls, path: Path, order: Order = "serpentine") -> Grid:
        """A CSV with columns x, y, z (metres) and optionally label; one row a point."""
        try:
            raw = read_bounded(path)
            if raw is None:
                raise ConfigError(f"{too_large(f'grid.csv = {str(path)!r}')}.",
                                  field="grid.csv", value=str(path),
                                  allowed="a readable CSV file with x, y, z columns")
            rows = list(csv.DictReader(io.StringIO(raw.decode("utf-8"), newline="")))
        except (OSError, UnicodeDecodeError, csv.Error) as exc:
            reason = getattr(exc, "strerror", None) or "it is not a UTF-8 CSV file"
            raise ConfigError(f"grid.csv = {str(path)!r} is not allowed: it cannot be read "
                              f"({reason}).", field="grid.csv", value=str(path),
                              allowed="a readable CSV file with x, y, z columns") from None
        points = []
        for i, row in enumerate(rows):
            try:
                x, y, z = (float(row[k]) for k in ("x", "y", "z"))
            except (KeyError, TypeError, ValueError):
                raise ConfigError(f"{path} row {i + 2} = {row!r} is not allowed: it needs "
                                  "numeric x, y and z columns (metres).", field="grid.csv",
                                  value=str(path), allowed="x, y, z columns") from None
            points.append(Point(i, x, y, z, row.get("label") or f"p{i}"))
        return cls(tuple(points), order)

    def xyz(self) -> np.ndarray:
        return np.array([p.xyz for p in self.points])

    def visiting_order(self) -> list[Point]:
        """Row-wise, or serpentine (every other row reversed, so the operator walks less)."""
        if self.order == "row-wise":
            return list(self.points)
        rows: dict[float, list[Point]] = {}
        for p in self.points:
            rows.setdefault(round(p.y, 6), []).append(p)
        ordered = []
        for k, (_, row) in enumerate(rows.items()):
            ordered += row[::-1] if k % 2 else row
        return ordered


@dataclass(frozen=True)
class Room:
    size_m: tuple[float, float, float]
    absorption: tuple[float, float, float, float, float, float]

    def contains(self, xyz: tuple[float, float, float]) -> bool:
        return all(0 < v < s for v, s in zip(xyz, self.size_m, strict=True))


def true_distances(grid: Grid, speaker: Speaker) -> np.ndarray:
    """Ground truth: the 3-D distance from the speaker to each point."""
    return np.linalg.norm(grid.xyz() - np.asarray(speaker.position_m), axis=1)


# the nearest a microphone may be to a speaker: the speaker (a tweeter under its reflecting
# half-sphere) and the microphone are centimetres across, and the model of spreading and
# directivity (and the mock's room, 1/r) is of a point source heard from afar
MIN_SPEAKER_DISTANCE_M = 0.1


def check_clearance(grid: Grid, position_m: Sequence[float], name: str = "the speaker") -> None:
    """Every grid point at least MIN_SPEAKER_DISTANCE_M from the speaker at position_m (its
    name in the sentence): a point at the speaker has no range to measure."""
    gaps = np.linalg.norm(grid.xyz() - np.asarray(position_m, dtype=float), axis=1)
    for p, gap in zip(grid.points, gaps, strict=True):
        if gap < MIN_SPEAKER_DISTANCE_M:
            raise ConfigError(f"grid point {p.index} at {gap:.3f} m from {name} is not "
                              f"allowed: a microphone must be at least "
                              f"{MIN_SPEAKER_DISTANCE_M:g} m from a speaker.",
                              field="grid.x_m", value=p.index,
                              allowed=f">= {MIN_SPEAKER_DISTANCE_M:g} m from {name}")


def check_inside(room: Room, grid: Grid, speaker: Speaker, name: str = "speaker") -> None:
    """The speaker (its set-up field `name`) and every grid point inside the room."""
    if not room.contains(speaker.position_m):
        raise ConfigError(f"{name}.position_m = {speaker.position_m} is not allowed: it must "
                          f"lie inside the room {room.size_m} m.", field=f"{name}.position_m",
                          value=speaker.position_m, allowed="inside the room")
    for p in grid.points:
        if not room.contains(p.xyz):
            raise ConfigError(f"grid point {p.index} at ({p.x:g}, {p.y:g}, {p.z:g}) m is not "
                              f"allowed: it must lie inside the room {room.size_m} m.",
                              field="grid.x_m", value=p.xyz, allowed="inside the room")
