"""The mock DAQ's ears: a microphone in a simulated room, as the driver's acoustics callable."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from labapp.acoustics.channel import AcousticChannel
from labapp.acoustics.receivers import Receiver, filtered_windows, input_noise
from labapp.config import ChirpConfig
from labapp.waveforms import ao_chirp_volts

DEFAULT_GAIN = 0.3 * 4 * np.pi  # about 0.3 V for the direct path at 1 m


@dataclass
class RoomMicrophone:
    """(ao_volts, ao_rate_hz, sample_times_s, receiver_xyz) -> microphone volts.

    The room plays the configured chirp exactly (closed form, at the true sample instants), so
    AO0 must carry that chirp: anything else is refused rather than heard wrongly. The
    amplifier is AC-coupled, so the drive's DC offset does not radiate. noise_v is the front
    end's own noise (RMS) at the ADC, white, seeded. receiver: hardware other than the
    modelled front end (acoustics.receivers, acoustics.chain), heard through its own filter
    instead of the channel's, with its own input noise (band-limited by that filter) drawn
    from the same seeded generator.
    """

    channel: AcousticChannel
    chirp: ChirpConfig
    gain: float = DEFAULT_GAIN
    noise_v: float = 0.0
    seed: int = 0
    receiver: Receiver | None = None
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed)

    def __call__(self, ao_volts: np.ndarray, ao_rate_hz: float, sample_times_s: np.ndarray,
                 receiver_xyz: tuple[float, float, float]) -> np.ndarray:
        expected = ao_chirp_volts(self.channel.chirp, ao_rate_hz, ao_volts.shape[1],
                                  self.chirp.amplitude_v, self.chirp.offset_v)
        if not np.allclose(ao_volts[0], expected, atol=1e-6):
            raise ValueError("AO0 does not carry the configured chirp: the simulated room can "
                             "only play the chirp of the configuration it was built with.")
        scale = self.gain * self.chirp.amplitude_v / 2.5
        xyz = np.asarray(receiver_xyz, dtype=float)
        heard = (self.channel.windows(xyz, sample_times_s) if self.receiver is None
                 else filtered_windows(self.receiver, self.channel, xyz, sample_times_s))
        volts = scale * heard[0]
        if self.receiver is not None and self.receiver.input_noise_v > 0:
            step = float(sample_times_s[1] - sample_times_s[0])
            volts = volts + input_noise(self.receiver, volts.size, step, self._rng)
        if self.noise_v > 0:
            volts = volts + self.noise_v * self._rng.standard_normal(volts.shape)
        return volts
