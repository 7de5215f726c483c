"""Random rooms for choosing estimator parameters (tuning) and judging them (evaluation).

The two sets come from different seeds, so no room, source, receiver, temperature or noise
draw is shared; parameters are chosen on the first and reported on the second.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from labapp.simulate.scene import Scene

TUNING_SEED = 101
EVALUATION_SEED = 202
SIZE_RANGE_M = ((4.0, 9.0), (3.0, 7.0), (2.4, 3.6))
ALPHA_RANGE = (0.05, 0.9)
TEMPERATURE_RANGE_C = (10.0, 30.0)
TEMPERATURE_ERROR_C = 2.0
DISTANCE_RANGE_M = (0.3, 9.0)
WALL_MARGIN_M = 0.2


@dataclass(frozen=True)
class DrawnRoom:
    scene: Scene
    receivers: np.ndarray

    def describe(self) -> dict[str, float]:
        s = self.scene
        return {"length_m": s.room_size_m[0], "width_m": s.room_size_m[1],
                "height_m": s.room_size_m[2], "alpha": s.alpha,
                "temperature_c": s.temperature_c,
                "assumed_error_c": s.assumed_temperature_error_c}


def draw_rooms(seed: int, rooms: int, receivers_per_room: int,
               temperature_error: bool = True) -> list[DrawnRoom]:
    """Shoebox rooms with uniform absorption, one source and receivers within coverage."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(rooms):
        size = tuple(float(rng.uniform(*r)) for r in SIZE_RANGE_M)
        source = _inside(rng, size, (0.8, size[2] - 0.3))
        error = float(rng.uniform(-TEMPERATURE_ERROR_C, TEMPERATURE_ERROR_C))
        scene = Scene("physical", float(rng.uniform(*ALPHA_RANGE)), room_size_m=size,  # type: ignore[arg-type]
                      source_xyz=tuple(source),  # type: ignore[arg-type]
                      temperature_c=float(rng.uniform(*TEMPERATURE_RANGE_C)),
                      assumed_temperature_error_c=error if temperature_error else 0.0)
        receivers: list[np.ndarray] = []
        while len(receivers) < receivers_per_room:
            point = _inside(rng, size, (0.5, 2.0))
            if DISTANCE_RANGE_M[0] <= np.linalg.norm(point - source) <= DISTANCE_RANGE_M[1]:
                receivers.append(point)
        out.append(DrawnRoom(scene, np.array(receivers)))
    return out


def _inside(rng: np.random.Generator, size: tuple[float, ...], z_range: tuple[float, float]
            ) -> np.ndarray:
    return np.array([rng.uniform(WALL_MARGIN_M, size[0] - WALL_MARGIN_M),
                     rng.uniform(WALL_MARGIN_M, size[1] - WALL_MARGIN_M),
                     rng.uniform(*z_range)])
