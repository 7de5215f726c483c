"""The receive chain of the paper's real parts, as the mock hears it by default.

labapp's processing models the receiver as a second-order Butterworth band-pass and white
noise at the ADC. The paper's hardware is none of that (docs/acoustics.md, "The receive
chain"): its tweeter (Fostex FT17H) rolls off above about 35 kHz, its MEMS microphone
(Knowles SPU1410LR5H) has a resonance inside the band, its two op-amp stages (TLV341) make an
active band-pass of their own, and the microphone's and the amplifier's noise enter *before*
that band-pass, so the noise the ADC sees is band-limited, not white. Each part is a field
of `[mock.chain]` in a set-up, so an operator can put in the parts they measured.

The responses are the parts' shapes as analog prototypes (scipy.signal.freqs): a
second-order low-pass for the tweeter's roll-off, a second-order resonance (unity below, a
peak of about q at resonance) for the microphone, and two stagger-tuned second-order
band-pass stages. The product is scaled to a peak of one over the chirp's band, so the
mock's signal levels stay those of labapp's own model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from labapp.errors import ConfigError

_BAND_HZ = (25_000.0, 45_000.0)  # where the scale to a peak of one is taken


def _require(ok: bool, name: str, value: object, allowed: str) -> None:
    if not ok:
        raise ConfigError(f"mock.chain.{name} = {value!r} is not allowed: {allowed}.",
                          field=f"mock.chain.{name}", value=value, allowed=allowed)


@dataclass(frozen=True)
class RealisticChain:
    """The speaker, microphone and active band-pass of the paper's prototype, and the noise
    that enters before the band-pass (docs/acoustics.md gives where each default is from)."""

    speaker_rolloff_hz: float = 35_000.0
    speaker_rolloff_q: float = 0.7
    mic_resonance_hz: float = 38_000.0
    mic_resonance_q: float = 3.0
    stage_centres_hz: tuple[float, float] = (27_000.0, 43_000.0)
    stage_q: tuple[float, float] = (1.4, 1.4)
    input_noise_v: float = 0.002

    def __post_init__(self) -> None:
        for field in ("speaker_rolloff_hz", "mic_resonance_hz"):
            value = getattr(self, field)
            _require(math.isfinite(value) and 5e3 <= value <= 90e3, field, value,
                     "it must be a frequency from 5000 to 90000 Hz")
        for field in ("speaker_rolloff_q", "mic_resonance_q"):
            value = getattr(self, field)
            _require(math.isfinite(value) and 0.3 <= value <= 30.0, field, value,
                     "it must be a quality factor from 0.3 to 30")
        _require(all(math.isfinite(f) and 5e3 <= f <= 90e3 for f in self.stage_centres_hz),
                 "stage_centres_hz", list(self.stage_centres_hz),
                 "each must be a frequency from 5000 to 90000 Hz")
        _require(all(math.isfinite(q) and 0.3 <= q <= 30.0 for q in self.stage_q),
                 "stage_q", list(self.stage_q), "each must be a quality factor from 0.3 to 30")
        _require(math.isfinite(self.input_noise_v) and self.input_noise_v >= 0.0,
                 "input_noise_v", self.input_noise_v, "it must be a non-negative voltage")

    @property
    def latency_s(self) -> float:
        """No latency of its own: the driver's mock.latency_s and mock.jitter_s give it."""
        return 0.0

    def response(self, frequency_hz: np.ndarray) -> np.ndarray:
        """The complex response H(f) from the air at the speaker to the ADC."""
        return self._scaled(frequency_hz, speaker=True)

    def noise_response(self, frequency_hz: np.ndarray) -> np.ndarray:
        """The response the input noise goes through: the band-pass stages alone, on the
        same scale as the signal's response."""
        return self._scaled(frequency_hz, speaker=False)

    def _scaled(self, frequency_hz: np.ndarray, speaker: bool) -> np.ndarray:
        f = np.asarray(frequency_hz, dtype=float)
        band = np.linspace(*_BAND_HZ, 401)
        scale = 1.0 / float(np.max(np.abs(self._parts(band, True))))
        h = self._parts(np.abs(f), speaker) * scale
        return np.where(f < 0, np.conj(h), h)

    def _parts(self, frequency_hz: np.ndarray, speaker: bool) -> np.ndarray:
        from scipy.signal import freqs

        w = 2 * np.pi * frequency_hz
        h = np.ones(w.shape, dtype=complex)
        if speaker:
            h = h * _low_pass(w, self.speaker_rolloff_hz, self.speaker_rolloff_q)
            h = h * _low_pass(w, self.mic_resonance_hz, self.mic_resonance_q)
        for centre, q in zip(self.stage_centres_hz, self.stage_q, strict=True):
            w0 = 2 * np.pi * centre
            h = h * freqs([w0 / q, 0.0], [1.0, w0 / q, w0 * w0], w)[1]
        return h


def _low_pass(w: np.ndarray, corner_hz: float, q: float) -> np.ndarray:
    """w0^2 / (s^2 + (w0 / q) s + w0^2): unity below the corner, about q at it."""
    from scipy.signal import freqs

    w0 = 2 * np.pi * corner_hz
    return freqs([w0 * w0], [1.0, w0 / q, w0 * w0], w)[1]
