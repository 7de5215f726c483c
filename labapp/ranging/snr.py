"""The window's noise, read outside the chirp's band: `multipath` stops adding echoes at it and
`adaptive` switches estimators on the SNR it gives."""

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
    """Per-sample noise variance of each window, read outside the chirp's band.

    Assumes white noise at the ADC (as simulated; amplifier noise after an analog band-pass
    would be under-read). A Hann-windowed FFT keeps the echoes' leakage 80 dB down 15 kHz from
    the band, so the bins outside it hold noise only.
    """
    import scipy.fft  # 0.3 s to import: on first use, not when the registry loads

    w = np.atleast_2d(np.asarray(windows, dtype=float))
    taper = np.hanning(comp.n_rx)
    spectrum = np.abs(scipy.fft.rfft(w * taper, axis=-1)) ** 2
    f = scipy.fft.rfftfreq(comp.n_rx, 1.0 / comp.fs_hz)
    lo = min(comp.chirp.f_start_hz, comp.chirp.f_stop_hz) - _BAND_MARGIN_HZ
    hi = max(comp.chirp.f_start_hz, comp.chirp.f_stop_hz) + _BAND_MARGIN_HZ
    outside = ((f > 0) & (f < lo)) | ((f > hi) & (f < f[-1]))
    return spectrum[:, outside].mean(axis=1) / np.sum(taper ** 2)
