"""Typed, frozen configuration of a ranging set-up, validated where it enters.

Every check raises :class:`ConfigError` with one sentence that names the field, the value
and what is allowed, so a user can fix a TOML file or a GUI field without reading code.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from labapp.errors import ConfigError
from labapp.schema import build
from labapp.waveforms import (
    CRAMER_MAX_WATER_FRACTION,
    speed_of_sound_mps,
    standard_wake_delay_s,
    water_vapour_fraction,
)

MIN_WINDOW_SAMPLES = 8



def _require(ok: bool, name: str, value: object, allowed: str) -> None:
    if not ok:
        raise ConfigError(f"{name} = {value!r} is not allowed: {allowed}.", name, value,
                          allowed)


def _positive(name: str, value: float) -> None:
    _require(math.isfinite(value) and value > 0, name, value, "it must be a positive number")


@dataclass(frozen=True)
class ChirpConfig:
    """The transmitted linear chirp and how the DAQ drives the amplifier with it."""

    f_start_hz: float = 45_000.0
    f_stop_hz: float = 25_000.0
    duration_s: float = 0.030
    amplitude_v: float = 2.5
    offset_v: float = 2.5

    def __post_init__(self) -> None:
        _positive("ranging.chirp.f_start_hz", self.f_start_hz)
        _positive("ranging.chirp.f_stop_hz", self.f_stop_hz)
        _positive("ranging.chirp.duration_s", self.duration_s)
        _require(self.f_stop_hz != self.f_start_hz, "ranging.chirp.f_stop_hz", self.f_stop_hz,
                 "it must differ from chirp.f_start_hz (a tone has no bandwidth to compress)")
        _require(
            math.isfinite(self.amplitude_v) and self.amplitude_v >= 0,
            "ranging.chirp.amplitude_v", self.amplitude_v, "it must be zero or positive",
        )
        _require(math.isfinite(self.offset_v), "ranging.chirp.offset_v", self.offset_v,
                 "it must be a finite number")


@dataclass(frozen=True)
class TimingConfig:
    """Receive window length and wake-up instant (T_A - T0); None means the standard scenario."""

    tau_rx_s: float = 0.001
    wake_delay_s: float | None = None

    def __post_init__(self) -> None:
        _positive("ranging.timing.tau_rx_s", self.tau_rx_s)
        if self.wake_delay_s is not None:
            _positive("ranging.timing.wake_delay_s", self.wake_delay_s)


@dataclass(frozen=True)
class AcquisitionConfig:
    """Sample rates of the receiver (AI) and transmitter (AO), the emulated node ADC, and the
    receiver's band-pass (front_end_band_hz): when given, the chirp is correlated as that
    band-pass shapes it, a matched filter that removes its group delay (about 22 us, 7.6 mm,
    for the paper's 25..45 kHz front end)."""

    ai_rate_hz: float = 196_000.0
    ao_rate_hz: float = 250_000.0
    adc_bits: int = 12
    adc_min_v: float = -1.0
    adc_max_v: float = 1.0
    front_end_band_hz: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.front_end_band_hz is not None:
            band = tuple(self.front_end_band_hz)
            object.__setattr__(self, "front_end_band_hz", band)
            _require(
                len(band) == 2 and all(math.isfinite(f) for f in band) and 0 < band[0] < band[1],
                "ranging.acquisition.front_end_band_hz", self.front_end_band_hz,
                "give [low, high] in Hz with 0 < low < high, or leave it out",
            )
        _positive("ranging.acquisition.ai_rate_hz", self.ai_rate_hz)
        _positive("ranging.acquisition.ao_rate_hz", self.ao_rate_hz)
        _require(
            isinstance(self.adc_bits, int) and 1 <= self.adc_bits <= 24,
            "ranging.acquisition.adc_bits", self.adc_bits, "it must be a whole number from 1 to 24",
        )
        _require(
            math.isfinite(self.adc_min_v) and math.isfinite(self.adc_max_v)
            and self.adc_max_v > self.adc_min_v,
            "ranging.acquisition.adc_max_v", self.adc_max_v,
            f"it must be a finite voltage above ranging.acquisition.adc_min_v ({self.adc_min_v} V)",
        )


@dataclass(frozen=True)
class EnvironmentConfig:
    """Air conditions; sound_speed_mps overrides the speed derived from them (Cramer)."""

    temperature_c: float = 20.0
    relative_humidity_pct: float = 50.0
    pressure_kpa: float = 101.325
    co2_ppm: float = 400.0  # carbon dioxide, for the speed of sound (outdoor air: about 420)
    sound_speed_mps: float | None = None

    def __post_init__(self) -> None:
        _require(
            math.isfinite(self.temperature_c) and -40.0 <= self.temperature_c <= 60.0,
            "ranging.environment.temperature_c", self.temperature_c, "it must be from -40 to 60 C",
        )
        _require(
            math.isfinite(self.relative_humidity_pct)
            and 0.0 <= self.relative_humidity_pct <= 100.0,
            "ranging.environment.relative_humidity_pct", self.relative_humidity_pct,
            "it must be from 0 to 100 %",
        )
        _positive("ranging.environment.pressure_kpa", self.pressure_kpa)
        _require(math.isfinite(self.co2_ppm) and 0.0 <= self.co2_ppm <= 10_000.0,
                 "ranging.environment.co2_ppm", self.co2_ppm, "it must be from 0 to 10000 ppm")
        if self.sound_speed_mps is None:
            water = water_vapour_fraction(self.temperature_c, self.relative_humidity_pct,
                                          self.pressure_kpa)
            _require(water <= CRAMER_MAX_WATER_FRACTION,
                     "ranging.environment.relative_humidity_pct", self.relative_humidity_pct,
                     f"at {self.temperature_c:g} C it makes the water vapour's mole fraction "
                     f"{water:.3f}, beyond the {CRAMER_MAX_WATER_FRACTION:g} the sound-speed "
                     "formula holds for; lower it, or give ranging.environment.sound_speed_mps")
        else:
            _require(
                math.isfinite(self.sound_speed_mps) and 250.0 <= self.sound_speed_mps <= 400.0,
                "ranging.environment.sound_speed_mps", self.sound_speed_mps,
                "it must be from 250 to 400 m/s (air), or left out to derive it from temperature",
            )

    @property
    def resolved_sound_speed_mps(self) -> float:
        if self.sound_speed_mps is not None:
            return self.sound_speed_mps
        return speed_of_sound_mps(self.temperature_c, self.relative_humidity_pct,
                                  self.pressure_kpa, self.co2_ppm)


@dataclass(frozen=True)
class RangingConfig:
    """Everything the signal chain needs to turn a receive window into a distance."""

    chirp: ChirpConfig = field(default_factory=ChirpConfig)
    timing: TimingConfig = field(default_factory=TimingConfig)
    acquisition: AcquisitionConfig = field(default_factory=AcquisitionConfig)
    environment: EnvironmentConfig = field(default_factory=EnvironmentConfig)

    def __post_init__(self) -> None:
        for rate_name, rate in (("ranging.acquisition.ai_rate_hz", self.acquisition.ai_rate_hz),
                                ("ranging.acquisition.ao_rate_hz", self.acquisition.ao_rate_hz)):
            nyquist = rate / 2.0
            for f_name in ("f_start_hz", "f_stop_hz"):
                f = getattr(self.chirp, f_name)
                _require(
                    f < nyquist, f"ranging.chirp.{f_name}", f,
                    f"it must be below the Nyquist frequency of {rate_name} ({nyquist:g} Hz)",
                )
        _require(
            self.timing.tau_rx_s < self.chirp.duration_s, "ranging.timing.tau_rx_s",
            self.timing.tau_rx_s,
            f"it must be shorter than chirp.duration_s ({self.chirp.duration_s} s)",
        )
        n_rx = self.window_samples
        _require(
            n_rx >= MIN_WINDOW_SAMPLES, "ranging.timing.tau_rx_s", self.timing.tau_rx_s,
            f"the window must hold at least {MIN_WINDOW_SAMPLES} samples at "
            f"{self.acquisition.ai_rate_hz:g} S/s (it holds {n_rx})",
        )

    @property
    def wake_delay_s(self) -> float:
        """T_A - T0: given, or the standard scenario (end of chirp minus tau_rx)."""
        if self.timing.wake_delay_s is not None:
            return self.timing.wake_delay_s
        return standard_wake_delay_s(self.chirp.duration_s, self.timing.tau_rx_s)

    @property
    def window_samples(self) -> int:
        return round(self.timing.tau_rx_s * self.acquisition.ai_rate_hz)

    @property
    def sound_speed_mps(self) -> float:
        return self.environment.resolved_sound_speed_mps

    @classmethod
    def paper(cls) -> RangingConfig:
        """The configuration of the paper's simulations: 196 kHz, 340 m/s, standard scenario."""
        return cls(environment=EnvironmentConfig(sound_speed_mps=340.0))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RangingConfig:
        """Build from nested mappings (parsed TOML/JSON) through the set-up schema: unknown
        keys and wrong types are errors naming the field, not ignored or a traceback."""
        return build(cls, "ranging", data)
