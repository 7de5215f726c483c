"""Reverberation time per octave band (ISO 3382) with pyfar and pyrato, and its uses.

From an impulse response, or from a recording of an exponential sweep and the sweep itself
(deconvolution): IEC 61260 octave filters (pyfar), the noise-compensated Schroeder integral of
Lundeby and Chu (pyrato), and T20 / T30 / EDT by linear regression (pyrato). Each band says
when its peak-to-noise ratio is too small for the T asked for (about 35 dB for T20, 45 dB for
T30). Sabine and Eyring turn a measured T60 into the room's mean absorption.
"""

from __future__ import annotations

import math
import struct
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from labapp.errors import UserError

# what scipy's WAV reader raises on a damaged or foreign file (zero channels or block size...)
WAV_UNREADABLE = (OSError, ValueError, TypeError, EOFError, ZeroDivisionError, struct.error,
                  IndexError, OverflowError)
OCTAVES_HZ = (250.0, 500.0, 1000.0, 2000.0, 4000.0, 8000.0)
NEEDED_PNR_DB = {"EDT": 20.0, "T20": 35.0, "T30": 45.0}


class RT60Error(UserError):
    pass


@dataclass(frozen=True)
class BandResult:
    band_hz: float
    edt_s: float
    t20_s: float
    t30_s: float
    peak_to_noise_db: float
    warning: str


def read_wav(path: Path, on_note: Callable[[str], None] | None = None
             ) -> tuple[np.ndarray, float]:
    """The first channel of a WAV file as float (PCM scaled to full scale = 1), and its rate.

    A file of several channels is analysed on its first; on_note, if given, is told so.
    """
    from scipy.io import wavfile

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", wavfile.WavFileWarning)  # unknown chunks: skipped
            fs, raw = wavfile.read(path)
    except WAV_UNREADABLE as exc:
        raise RT60Error(f"{path} could not be read as a WAV file ({exc}).") from None
    raw = np.asarray(raw)
    if raw.ndim > 1:
        if raw.shape[1] < 1:
            raise RT60Error(f"{path} has no channels: a WAV file needs at least one.")
        if raw.shape[1] > 1 and on_note is not None:
            on_note(f"{path} has {raw.shape[1]} channels: only the first is analysed.")
        raw = raw[:, 0]
    if raw.dtype == np.uint8:  # 8-bit PCM is offset binary: 128 is zero
        data = (raw.astype(float) - 128.0) / 128.0
    elif np.issubdtype(raw.dtype, np.integer):  # two's complement, full scale 2**(bits - 1)
        data = raw.astype(float) / -float(np.iinfo(raw.dtype).min)
    else:
        data = raw.astype(float)
    if not (math.isfinite(fs) and fs > 0):
        raise RT60Error(f"{path} has sample rate {fs!r} Hz, which is not allowed: it must be "
                        "positive.")
    if not np.all(np.isfinite(data)):
        raise RT60Error(f"{path} holds NaN or infinite samples: every sample must be a finite "
                        "number.")
    return data, float(fs)


SWEEP_FS_HZ = (8_000.0, 384_000.0)  # the rates sound cards play
SWEEP_S = (0.1, 600.0)  # 0.1 s holds pyfar's fade-out at any rate; 10 min is plenty


def write_sweep(out: Path, fs_hz: float, duration_s: float, f_start_hz: float,
                f_stop_hz: float) -> None:
    """The sweep to play for an RT60 measurement, written whole to a WAV file or not at all
    (labapp sweep and the GUI's RT60 tab); a value out of range is one sentence."""
    from scipy.io import wavfile

    from labapp.outfiles import new_file, written

    for option, value, (low, high), unit in (("--fs", fs_hz, SWEEP_FS_HZ, "Hz"),
                                              ("--duration", duration_s, SWEEP_S, "s")):
        if not low <= value <= high:
            raise RT60Error(f"{option} {value:g} is not allowed: it must be from {low:g} "
                            f"to {high:g} {unit}.")
    if not (0 < f_start_hz < f_stop_hz < fs_hz / 2):
        raise RT60Error(f"sweep {f_start_hz:g} .. {f_stop_hz:g} Hz is not allowed: it must "
                        f"rise and stay below the Nyquist frequency ({fs_hz / 2:g} Hz).")
    sweep = exponential_sweep(f_start_hz, f_stop_hz, duration_s, fs_hz)
    with written(new_file(out, "file"), "file", new=True) as partial:
        wavfile.write(partial, int(fs_hz), sweep.astype("float32"))


def exponential_sweep(f_start_hz: float, f_stop_hz: float, duration_s: float,
                      fs_hz: float) -> np.ndarray:
    """The exponential sine sweep (Farina) to play for an RT60 measurement."""
    import pyfar as pf

    return pf.signals.exponential_sweep_time(
        round(duration_s * fs_hz), (f_start_hz, f_stop_hz), sampling_rate=fs_hz).time[0]


def impulse_response_from_sweep(recording: np.ndarray, sweep: np.ndarray, fs_hz: float,
                                band_hz: tuple[float, float] = (100.0, 16_000.0)) -> np.ndarray:
    """Deconvolve a sweep recording by the sweep that was played (pyfar), up to a scale.

    The result keeps the causal part the recording can hold: its length minus the sweep's
    (the room's response after the sweep ended), so no empty tail fools the noise estimate.
    Both are scaled to a peak of 1 first (the decay does not depend on the level), so no
    level, however large or small, overflows the spectral division.
    """
    import pyfar as pf

    if sweep.size < 16 or not np.any(sweep):
        raise RT60Error(f"the sweep ({sweep.size} samples) is empty or silent: give the WAV of "
                        "the sweep that was played.")
    keep = recording.size - sweep.size + 1
    if keep < fs_hz * 0.05:
        raise RT60Error(f"the recording ({recording.size / fs_hz:.2f} s) is not longer than "
                        f"the sweep ({sweep.size / fs_hz:.2f} s): record the room's decay "
                        "after the sweep ends.")
    if not np.any(recording):
        raise RT60Error("the recording is silent: there is no room response to deconvolve.")
    recording = recording / np.abs(recording).max()
    sweep = sweep / np.abs(sweep).max()
    n = max(recording.size, sweep.size)
    out = pf.dsp.deconvolve(pf.Signal(recording, fs_hz), pf.Signal(sweep, fs_hz),
                            fft_length=2 * n, frequency_range=band_hz)
    return out.time[0][:keep]


def _check_bands(bands: Sequence[float], fs_hz: float, n: int,
                 what: str = "the recording") -> None:
    for f in bands:
        if not (math.isfinite(f) and f > 0):
            raise RT60Error(f"band {f!r} Hz is not allowed: a band is a positive frequency.")
        upper = f * math.sqrt(2.0)
        if upper >= fs_hz / 2:
            raise RT60Error(f"band {f:g} Hz is not allowed: its upper edge ({upper:.0f} Hz) "
                            f"is above the Nyquist frequency of the {fs_hz:g} Hz recording.")
        if n / fs_hz < 8.0 / f:
            raise RT60Error(f"band {f:g} Hz is not allowed: {what} ({n / fs_hz:.3f} s) "
                            "is too short to hold a decay in that band.")


def rt60_from_ir(ir: np.ndarray, fs_hz: float, bands: Sequence[float] = OCTAVES_HZ,
                 on_decay: Callable[[float, np.ndarray, np.ndarray], None] | None = None
                 ) -> list[BandResult]:
    """EDT, T20 and T30 in each octave band of an impulse response; on_decay(band, time_s,
    decay_db) receives each band's energy decay curve (the GUI's decay plot)."""
    import pyfar as pf
    import pyrato.edc
    import pyrato.parameters

    ir = np.asarray(ir, dtype=float).ravel()
    if not np.all(np.isfinite(ir)):
        raise RT60Error("the impulse response holds NaN or infinite values: every sample must "
                        "be a finite number.")
    _check_bands(bands, fs_hz, ir.size)
    if ir.size < 16 or not np.any(ir):
        raise RT60Error("the impulse response is empty or silent: there is no decay to "
                        "measure.")
    # From the peak to the last non-zero sample. Trailing digital silence (zero padding, or a
    # 16-bit decay rounded to 0 once below half a step) is no noise floor: in it the octave
    # filters ring down for ever, and Lundeby's noise estimate, which needs a floor the decay
    # meets, finds none and fails.
    start, stop = int(np.argmax(np.abs(ir))), int(np.flatnonzero(ir)[-1]) + 1
    _check_bands(bands, fs_hz, stop - start, "the decay from the peak to the last non-zero "
                 "sample")
    # scaled to a peak of 1: the decay does not depend on the level, and energies of any level
    # then neither overflow nor underflow
    signal = pf.Signal(ir[start:stop] / abs(ir[start]), fs_hz)
    lo, hi = min(bands) / 1.2, max(bands) * 1.2
    filtered = pf.dsp.filter.fractional_octave_bands(signal, 1, frequency_range=(lo, hi))
    centres = pf.constants.fractional_octave_frequencies_exact(1, (lo, hi))[0]
    results = []
    for band in bands:
        k = int(np.argmin(np.abs(np.log(centres / band))))
        band_signal = pf.Signal(filtered.time[k], fs_hz)
        energy = band_signal.time[0] ** 2
        noise = float(np.mean(energy[-max(len(energy) // 10, 1):]))
        pnr = 10 * math.log10(energy.max() / max(noise, 1e-300))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                edc = pyrato.edc.energy_decay_curve_chu_lundeby(band_signal, normalize=True)
                values = {t: float(np.ravel(
                    pyrato.parameters.reverberation_time_linear_regression(edc, T=t))[0])
                    for t in ("EDT", "T20", "T30")}
                if on_decay is not None:
                    on_decay(band, np.asarray(edc.times), 10 * np.log10(np.maximum(
                        np.asarray(edc.time[0]), 1e-30)))
            except (ValueError, IndexError, ZeroDivisionError) as exc:
                raise RT60Error(f"band {band:g} Hz has no measurable decay ({exc}): check "
                                "that the file holds an impulse response or a sweep "
                                "recording.") from None
        short = [t for t, need in NEEDED_PNR_DB.items() if pnr < need]
        warning = (f"peak-to-noise {pnr:.0f} dB is too small for {', '.join(short)}"
                   if short else "")
        results.append(BandResult(band, values["EDT"], values["T20"], values["T30"], pnr,
                                  warning))
    return results


def summarize_log(measurements: pd.DataFrame) -> pd.DataFrame:
    """Repeated RT60 values per band -> mean and uncertainty (sample standard deviation, %).

    measurements: columns band_hz, rt60_s (one row per measurement and band).
    """
    if (measurements["rt60_s"] <= 0).any() or not np.isfinite(measurements["rt60_s"]).all():
        bad = measurements.loc[~(measurements["rt60_s"] > 0)].iloc[0]
        raise RT60Error(f"rt60_s = {float(bad['rt60_s'])!r} at {bad['band_hz']:g} Hz is not "
                        "allowed: reverberation times are positive seconds.")
    grouped = measurements.groupby("band_hz")["rt60_s"]
    table = pd.DataFrame({"mean_s": grouped.mean(), "n": grouped.count()})
    table["uncertainty_pct"] = 100 * grouped.std(ddof=1) / table["mean_s"]
    return table


def sabine_absorption(t60_s: float, volume_m3: float, surface_m2: float) -> float:
    """Mean absorption coefficient from Sabine, T60 = 0.161 V / (S alpha)."""
    return 0.161 * volume_m3 / (surface_m2 * t60_s)


def eyring_absorption(t60_s: float, volume_m3: float, surface_m2: float) -> float:
    """Mean absorption coefficient from Eyring, T60 = 0.161 V / (-S ln(1 - alpha))."""
    return 1.0 - math.exp(-0.161 * volume_m3 / (surface_m2 * t60_s))


def room_volume_surface(size_m: Sequence[float]) -> tuple[float, float]:
    lx, ly, lz = size_m
    return lx * ly * lz, 2 * (lx * ly + lx * lz + ly * lz)
