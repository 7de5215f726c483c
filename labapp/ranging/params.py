"""Shared rules for estimator parameters: the authors' units, and one-sentence range errors."""

from __future__ import annotations

import math

from labapp.config import ConfigError

PAPER_FS_HZ = 196_000.0
PAPER_C_MPS = 340.0


def paper_samples_m(samples: int) -> float:
    """A lag count of the authors' 196 kHz, 340 m/s set-up as a distance, so it scales with fs."""
    return samples * PAPER_C_MPS / PAPER_FS_HZ


def check_range(name: str, value: float, lo: float, hi: float, allowed: str) -> None:
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ConfigError(f"{name} = {value!r} is not allowed: {allowed}.")


def check_whole(name: str, value: int, lo: int, hi: int, what: str) -> None:
    if not (isinstance(value, int) and lo <= value <= hi):
        raise ConfigError(f"{name} = {value!r} is not allowed: it must be a whole number of "
                          f"{what} from {lo} to {hi}.")
