"""The acoustic channel: chirp + timing + receiver position -> microphone signal.

The received window is the sum over image paths of the chirp at each path's delay, evaluated
in closed form at the receiver's sample instants (no fractional-delay filter, no hidden offset).
Frequency-dependent effects (air absorption, the front end) act on each path at the chirp's
instantaneous frequency, which moves only 667 Hz across a 1 ms window.

Two models:
- `paper`: delays rounded to whole samples, frequency-independent reflections, no air
  absorption, no front end: what the authors' image-source tool did.
- `physical`: fractional delays, ISO 9613-1 air absorption per path, the 25..45 kHz front end,
  sound speed from temperature.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from labapp.acoustics.room import Paths, ShoeboxRoom, image_sources
from labapp.acoustics.transducers import (
    BandPass,
    Directivity,
    Omni,
    air_attenuation_db_per_m,
)
from labapp.config import ConfigError, EnvironmentConfig
from labapp.waveforms import Chirp

Mode = Literal["paper", "physical"]
_CHUNK = 32
_GRID_STEP_HZ = 5.0


@dataclass(frozen=True)
class ChannelModel:
    mode: Mode
    integer_delays: bool
    air_absorption: bool
    front_end: BandPass | None

    @classmethod
    def of(cls, mode: Mode) -> ChannelModel:
        if mode == "paper":
            return cls("paper", True, False, None)
        if mode == "physical":
            return cls("physical", False, True, BandPass())
        raise ConfigError(f"mode = {mode!r} is not allowed: it must be 'paper' or 'physical'.")


@dataclass
class AcousticChannel:
    """A source in a room, heard by receivers at given positions."""

    room: ShoeboxRoom
    source_xyz: np.ndarray
    chirp: Chirp
    model: ChannelModel
    environment: EnvironmentConfig = field(default_factory=EnvironmentConfig)
    directivity: Directivity = field(default_factory=Omni)
    gain: float = 1.0
    max_reflections: int | None = None  # a diagnostic cap; None hears every audible path

    def __post_init__(self) -> None:
        self.source_xyz = np.asarray(self.source_xyz, dtype=float)
        self.room.check_inside("source", self.source_xyz)
        lo = min(self.chirp.f_start_hz, self.chirp.f_stop_hz) - 100.0
        hi = max(self.chirp.f_start_hz, self.chirp.f_stop_hz) + 100.0
        self._grid_hz = np.arange(lo, hi + _GRID_STEP_HZ, _GRID_STEP_HZ)
        self._front_end = (self.model.front_end.response(self._grid_hz)
                           if self.model.front_end else np.ones(self._grid_hz.size, complex))
        self._air_db_per_m = (air_attenuation_db_per_m(
            self._grid_hz, self.environment.temperature_c,
            self.environment.relative_humidity_pct, self.environment.pressure_kpa)
            if self.model.air_absorption else np.zeros(self._grid_hz.size))

    @property
    def sound_speed_mps(self) -> float:
        return self.environment.resolved_sound_speed_mps

    def front_end_response(self, frequency_hz: np.ndarray) -> np.ndarray:
        """The modelled front end at these frequencies (1 where the model has none)."""
        f = np.asarray(frequency_hz, dtype=float)
        return (np.interp(f, self._grid_hz, self._front_end.real)
                + 1j * np.interp(f, self._grid_hz, self._front_end.imag))

    def paths(self, receivers: np.ndarray, first_sample_s: float, last_sample_s: float) -> Paths:
        """Image paths whose delay lets some of the chirp fall in [first, last] sample times."""
        c = self.sound_speed_mps
        return image_sources(self.room, self.source_xyz, receivers,
                             max_path_m=c * last_sample_s + 1e-9,
                             min_path_m=max(0.0, c * (first_sample_s - self.chirp.duration_s)),
                             max_reflections=self.max_reflections)

    def windows(self, receivers: np.ndarray, sample_times_s: np.ndarray,
                analytic: bool = False) -> np.ndarray:
        """Noise-free microphone signal (n_receivers, n_samples) at times after T0.

        analytic=True returns the complex analytic signal (real part: the signal itself).
        """
        t = np.asarray(sample_times_s, dtype=float)
        receivers = np.atleast_2d(np.asarray(receivers, dtype=float))
        paths = self.paths(receivers, float(t[0]), float(t[-1]))
        out = np.empty((receivers.shape[0], t.size), dtype=complex)
        for start in range(0, receivers.shape[0], _CHUNK):
            rows = slice(start, start + _CHUNK)
            out[rows] = self._sum_paths(paths.length_m[rows], paths.gain[rows],
                                        paths.departure[rows], t)
        return out if analytic else out.real

    def _sum_paths(self, length: np.ndarray, gain: np.ndarray, departure: np.ndarray,
                   t: np.ndarray) -> np.ndarray:
        delay = length / self.sound_speed_mps
        if self.model.integer_delays:
            fs = 1.0 / (t[1] - t[0])
            delay = np.round(delay * fs) / fs
        emitted = t[None, None, :] - delay[:, :, None]
        f_inst = np.clip(self.chirp.instantaneous_frequency_hz(emitted), self._grid_hz[0],
                         self._grid_hz[-1])
        centre_hz = self.chirp.instantaneous_frequency_hz(t.mean() - delay)
        amplitude = self.gain * gain * self.directivity.gain(departure, centre_hz)
        response = self.front_end_response(f_inst)
        if self.model.air_absorption:
            db = np.interp(f_inst, self._grid_hz, self._air_db_per_m) * length[:, :, None]
            response = response * 10.0 ** (-db / 20.0)
        field_ = amplitude[:, :, None] * response * self.chirp.analytic(emitted)
        return field_.sum(axis=1)
