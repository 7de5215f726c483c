"""The window's noise, read outside the chirp's band and scaled to the band by the chain's
noise colour: `multipath` stops adding echoes at it, `adaptive` switches estimators on the SNR
it gives and fusion tests its windows' coherence against it."""

from __future__ import annotations

import numpy as np

from labapp.ranging.compression import PulseCompressor

_BAND_MARGIN_HZ = 5e3  # out-of-band noise is read this far from the chirp's band


def window_snr_db(comp: PulseCompressor, windows: np.ndarray) -> np.ndarray:
    """The window SNR estimated from its out-of-band spectrum (see noise_variance)."""
    w = np.atleast_2d(np.asarray(windows, dtype=float))
    noise = noise_variance(comp, w)
    power = np.mean(w * w, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return 10 * np.log10(np.maximum(power - noise, 0.0) / noise)


def noise_variance(comp: PulseCompressor, windows: np.ndarray) -> np.ndarray:
    """Per-sample noise variance of each window: read outside the chirp's band, times the
    chain's noise ratio (PulseCompressor.noise_ratio).

    The window's signal fills the whole band (each echo hears another part of the chirp),
    so the noise can be read only outside it: a Hann-windowed FFT keeps the echoes' leakage
    80 dB down 15 kHz from the band, so the bins there hold noise only. That reading is the
    noise in band only when the noise is white. On real hardware the microphone's and the
    amplifier's noise pass the band-pass, so the noise is band-limited and the bins outside
    the band under-read it (by 10 dB on the realistic chain, acoustics.chain). A calibration
    measures the ratio where the noise lives, from its points' repeated windows
    (ranging.calibration.noise_ratio), and the compressor carries it; without one it is 1.
    """
    import scipy.fft  # 0.3 s to import: on first use, not when the registry loads

    w = np.atleast_2d(np.asarray(windows, dtype=float))
    taper = np.hanning(comp.n_rx)
    spectrum = np.abs(scipy.fft.rfft(w * taper, axis=-1)) ** 2
    f = scipy.fft.rfftfreq(comp.n_rx, 1.0 / comp.fs_hz)
    lo = min(comp.chirp.f_start_hz, comp.chirp.f_stop_hz) - _BAND_MARGIN_HZ
    hi = max(comp.chirp.f_start_hz, comp.chirp.f_stop_hz) + _BAND_MARGIN_HZ
    outside = ((f > 0) & (f < lo)) | ((f > hi) & (f < f[-1]))
    return comp.noise_ratio * spectrum[:, outside].mean(axis=1) / np.sum(taper ** 2)
