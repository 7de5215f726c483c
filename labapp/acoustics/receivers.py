"""Receivers that labapp's front-end model does not describe: the hardware it may meet.

labapp's processing assumes a second-order Butterworth band-pass and applies it to each path
at the chirp's instantaneous frequency (transducers.BandPass, AcousticChannel). A real chain
is never exactly that. Here a receiver is an analog filter designed by scipy.signal (other
band-pass orders and types, a resonant transducer) and a fixed trigger latency, applied by a
separate code path: the room's pressure (the channel without any front end) is computed on
the receiver's own clock from well before the window, filtered in the frequency domain by the
analog response, then read at the window's samples. The mock (`mock.receiver` in a set-up),
the tests and the calibration study use it to check what the estimators do on hardware they
were not matched to.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal, Protocol

import numpy as np

from labapp.acoustics.channel import AcousticChannel, ChannelModel
from labapp.errors import ConfigError

FilterType = Literal["butter", "cheby1", "ellip", "bessel"]
SETTLE_S = 0.004  # the filter's memory kept before the window (high-Q edges ring ~1 ms)
_FADE_S = 0.0005  # the pressure fades in over this, so the start of the record is band-limited
_CHUNK = 8  # receivers simulated together (each: paths x (settle + window) samples)


@dataclass(frozen=True)
class ForeignReceiver:
    """An analog band-pass (scipy.signal.iirfilter), optionally behind a second-order
    resonance (a transducer of quality factor q at resonance_hz), and a trigger latency:
    the receiver samples latency_s after the instant the processing assumes."""

    name: str
    ftype: FilterType = "butter"
    order: int = 2
    low_hz: float = 25_000.0
    high_hz: float = 45_000.0
    ripple_db: float = 0.5
    stop_db: float = 40.0
    resonance_hz: float | None = None
    q: float = 8.0
    latency_s: float = 0.0

    def response(self, frequency_hz: np.ndarray) -> np.ndarray:
        """The complex response H(f), latency excluded."""
        from scipy.signal import freqs_zpk, iirfilter

        f = np.asarray(frequency_hz, dtype=float)
        band = [2 * np.pi * self.low_hz, 2 * np.pi * self.high_hz]
        z, p, k = iirfilter(self.order, band, rp=self.ripple_db, rs=self.stop_db,
                            btype="bandpass", analog=True, ftype=self.ftype, output="zpk")
        h = freqs_zpk(z, p, k, 2 * np.pi * np.abs(f.ravel()))[1].reshape(f.shape)
        if self.resonance_hz is not None:
            # (w0/q) s / (s^2 + (w0/q) s + w0^2): unity at resonance, phase 0 there
            s, w0 = 2j * np.pi * np.abs(f), 2 * np.pi * self.resonance_hz
            h = h * (w0 / self.q) * s / (s * s + (w0 / self.q) * s + w0 * w0)
        return np.where(f < 0, np.conj(h), h)

    @property
    def input_noise_v(self) -> float:
        """None of its own: the mock's white noise at the ADC (mock.noise_v) stands alone."""
        return 0.0

    def noise_response(self, frequency_hz: np.ndarray) -> np.ndarray:
        return self.response(frequency_hz)

    def windows(self, channel: AcousticChannel, receivers: np.ndarray,
                sample_times_s: np.ndarray) -> np.ndarray:
        """The windows this receiver records (n_receivers, n_samples), noise-free."""
        return filtered_windows(self, channel, receivers, sample_times_s)


class Receiver(Protocol):
    """What filtered_windows needs of a receiver: its responses, its noise entering before
    its filter, and its trigger latency."""

    @property
    def latency_s(self) -> float: ...

    @property
    def input_noise_v(self) -> float: ...

    def response(self, frequency_hz: np.ndarray) -> np.ndarray: ...

    def noise_response(self, frequency_hz: np.ndarray) -> np.ndarray: ...


def filtered_windows(rx: Receiver, channel: AcousticChannel, receivers: np.ndarray,
                     sample_times_s: np.ndarray) -> np.ndarray:
    """The windows a receiver records (n_receivers, n_samples), noise-free.

    channel's own front end is ignored: the pressure comes from the same room without one,
    and the receiver's filter acts on it in time (exactly, for a band-limited record: the FFT
    of the zero-padded record times the analog response)."""
    import scipy.fft

    t = np.asarray(sample_times_s, dtype=float)
    step = float(t[1] - t[0])
    settle = math.ceil(SETTLE_S / step)
    grid = t[0] + rx.latency_s + np.arange(-settle, t.size) * step
    bare = replace(channel, model=ChannelModel(channel.model.mode,
                                               channel.model.integer_delays,
                                               channel.model.air_absorption, None))
    fade = np.clip(np.arange(grid.size) * step / _FADE_S, 0.0, 1.0)
    nfft = scipy.fft.next_fast_len(4 * grid.size, real=True)
    h = rx.response(scipy.fft.rfftfreq(nfft, step))
    receivers = np.atleast_2d(np.asarray(receivers, dtype=float))
    out = np.empty((receivers.shape[0], t.size))
    for start in range(0, receivers.shape[0], _CHUNK):
        pressure = bare.windows(receivers[start:start + _CHUNK], grid) * fade
        filtered = scipy.fft.irfft(scipy.fft.rfft(pressure, nfft, axis=-1) * h, nfft,
                                   axis=-1)
        out[start:start + _CHUNK] = filtered[:, settle:settle + t.size]
    return out


def input_noise(rx: Receiver, n_samples: int, step_s: float, rng: np.random.Generator
                ) -> np.ndarray:
    """The receiver's own noise as its window holds it: drawn white from well before the
    window, through noise_response, so it arrives band-limited with input_noise_v RMS."""
    import scipy.fft

    settle = math.ceil(SETTLE_S / step_s)
    n = settle + n_samples
    nfft = scipy.fft.next_fast_len(4 * n, real=True)
    h = rx.noise_response(scipy.fft.rfftfreq(nfft, step_s))
    # unit white noise has variance sum over all nfft bins of |H_k|^2 / nfft after the filter
    weight = np.full(h.size, 2.0)
    weight[0] = 1.0
    if nfft % 2 == 0:
        weight[-1] = 1.0
    unit_rms = math.sqrt(float(np.sum(weight * np.abs(h) ** 2)) / nfft)
    white = rng.standard_normal(n)
    coloured = scipy.fft.irfft(scipy.fft.rfft(white, nfft) * h, nfft)[settle:n]
    return coloured * (rx.input_noise_v / unit_rms)


# Receivers the mock and the studies know by name (mock.receiver = NAME in a set-up).
RECEIVERS: dict[str, ForeignReceiver] = {r.name: r for r in (
    ForeignReceiver("butter2"),  # labapp's own model, by the independent path: a control
    ForeignReceiver("butter4", order=4),
    ForeignReceiver("butter8", order=8),
    ForeignReceiver("cheby1-4", ftype="cheby1", order=4),
    ForeignReceiver("ellip-3", ftype="ellip", order=3),
    ForeignReceiver("bessel4", ftype="bessel", order=4),
    ForeignReceiver("resonant-40k", resonance_hz=40_000.0, q=8.0),
    ForeignReceiver("butter4-latency5us", order=4, latency_s=5e-6),
    ForeignReceiver("resonant-38k-latency3us", order=4, resonance_hz=38_000.0, q=5.0,
                    latency_s=3e-6),
)}


def receiver(name: str, field: str = "mock.receiver") -> ForeignReceiver:
    """A receiver of RECEIVERS by name; a one-sentence error naming the field otherwise."""
    try:
        return RECEIVERS[name]
    except KeyError:
        raise ConfigError(f"{field} = {name!r} is not allowed: it must be 'realistic' (the "
                          f"chain of [mock.chain]), 'model' (labapp's own front end) or one "
                          f"of {', '.join(RECEIVERS)}.", field=field, value=name,
                          allowed=("realistic", "model", *RECEIVERS)) from None
