"""Pulse compression: one FFT correlation of the receive window against the chirp.

Layout (docs/reference.md section 2, generalised). The reference is the chirp sampled on the
receiver's own grid, t_j = T_A + (j - n0) / fs for j = 0 .. n_ref - 1, so reference sample n0
is the wake-up instant; with the paper's numbers (fs = 196 kHz, T_A = 29 ms) t_j = j / fs
exactly and n_ref = 5881. The correlation at lag m (samples) is

    R(m) = sum_k w[k] z*[n0 + k - m],   distance d = m c / fs,

over every lag with overlap plus one zero guard lag at each end: m = n0 - n_ref .. n0 + n_rx.
The authors' MATLAB index (xcorr of a zero-padded 30 ms record, 11761 lags) is x = m + n_ref,
which runs 5684 .. 11761 in their configuration, and x = 5881 + d fs / c.

z is the analytic chirp exp(j phase), so Re R is the authors' real correlation and |R| its
analytic envelope, from one complex FFT.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from labapp.acoustics.transducers import BandPass
from labapp.config import RangingConfig
from labapp.waveforms import Chirp


@dataclass(frozen=True)
class CompressorLayout:
    """What a compressor is built from: the chirp, the receiver's clock (sample rate, wake-up
    instant), its window length, the sound speed and the front end the reference is matched
    to. Frozen and hashable: a job for a worker process carries it, and compressors are
    cached on it (cached_compressor)."""

    chirp: Chirp
    fs_hz: float
    wake_delay_s: float
    n_rx: int
    sound_speed_mps: float
    front_end: BandPass | None = None

    @classmethod
    def from_config(cls, config: RangingConfig, fs_hz: float | None = None,
                    sound_speed_mps: float | None = None, wake_delay_s: float | None = None
                    ) -> CompressorLayout:
        """A configuration's layout, the overrides applied (see PulseCompressor.from_config)."""
        c = config.chirp
        fs = config.acquisition.ai_rate_hz if fs_hz is None else fs_hz
        band = config.acquisition.front_end_band_hz
        return cls(Chirp(c.f_start_hz, c.f_stop_hz, c.duration_s), fs,
                   config.wake_delay_s if wake_delay_s is None else wake_delay_s,
                   round(config.timing.tau_rx_s * fs),
                   config.sound_speed_mps if sound_speed_mps is None else sound_speed_mps,
                   BandPass(*band) if band else None)


class PulseCompressor:
    """Correlates receive windows with the chirp and maps lags to distances."""

    def __init__(self, chirp: Chirp, fs_hz: float, wake_delay_s: float, n_rx: int,
                 sound_speed_mps: float,
                 front_end: Callable[[np.ndarray], np.ndarray] | None = None,
                 measured_gain: Callable[[np.ndarray], np.ndarray] | None = None,
                 noise_ratio: float = 1.0) -> None:
        """front_end: the receiver's known complex response H(f); the reference then becomes
        the chirp as that front end shapes it, H(f_inst) exp(j phase), a matched filter whose
        peak stays at the true delay despite the front end's group delay. measured_gain: the
        chain's gain beyond it (BandPass.measured_gain), for the first-path rules alone.
        noise_ratio: the window's noise variance over its out-of-band reading, as a
        calibration measured it (1: white noise; ranging.snr)."""
        self.chirp = chirp
        self.front_end = front_end
        self.measured_gain = measured_gain
        self.noise_ratio = float(noise_ratio)
        self.fs_hz = float(fs_hz)
        self.wake_delay_s = float(wake_delay_s)
        self.n_rx = int(n_rx)
        self.sound_speed_mps = float(sound_speed_mps)
        self.n0 = round(self.wake_delay_s * self.fs_hz)
        self.n_ref = math.floor(chirp.duration_s * self.fs_hz + 1e-9) + 1
        self.lags = np.arange(self.n0 - self.n_ref, self.n0 + self.n_rx + 1)
        self.distance_m = self.lags * self.sound_speed_mps / self.fs_hz
        self.paper_index = self.lags + self.n_ref

    # The reference, the FFT size and the spectra are built on first use: the layout alone
    # (lags, costs: `labapp estimators`) needs neither scipy.fft (0.3 s to import) nor the
    # front end's response (scipy.signal, 0.7 s).

    @cached_property
    def nfft(self) -> int:
        import scipy.fft

        return int(scipy.fft.next_fast_len(self.n_ref + self.n_rx + 1, real=True))

    def _on_lags(self, circular: np.ndarray) -> np.ndarray:
        """The lags of a circular correlation (..., nfft), in order: m = -n_ref .. n_rx sits at
        (m mod nfft), so the axis is its last n_ref values, then its first n_rx + 1."""
        return np.concatenate((circular[..., self.nfft - self.n_ref:],
                               circular[..., :self.n_rx + 1]), axis=-1)

    @cached_property
    def reference(self) -> np.ndarray:
        """The chirp on the receiver's grid (through the front end if there is one)."""
        # Shift the grid by the fraction of a sample that T_A * fs leaves, so that lag 0 is
        # exactly zero delay on the receiver's clock.
        chirp = self.chirp
        t_ref = self.wake_delay_s + (np.arange(self.n_ref) - self.n0) / self.fs_hz
        reference = chirp.analytic(t_ref)
        if self.front_end is not None:
            inside = chirp.support(t_ref)
            reference = reference * np.where(
                inside, self.front_end(chirp.instantaneous_frequency_hz(t_ref)), 0.0)
        return reference

    @cached_property
    def _ref_fft(self) -> np.ndarray:
        import scipy.fft

        return np.conj(scipy.fft.fft(self.reference, self.nfft))

    @cached_property
    def _ref_rfft(self) -> np.ndarray:
        import scipy.fft

        return np.conj(scipy.fft.rfft(self.reference.real, self.nfft))

    @classmethod
    def from_config(cls, config: RangingConfig, fs_hz: float | None = None,
                    sound_speed_mps: float | None = None,
                    wake_delay_s: float | None = None) -> PulseCompressor:
        """Compressor for a configuration; fs_hz and wake_delay_s let processing use the
        device's true sample rate and trigger instant instead of the requested ones."""
        return cls.from_layout(CompressorLayout.from_config(config, fs_hz, sound_speed_mps,
                                                            wake_delay_s))

    @classmethod
    def from_layout(cls, layout: CompressorLayout) -> PulseCompressor:
        """A new compressor for a layout (cached_compressor shares one per layout)."""
        front_end = layout.front_end
        return cls(layout.chirp, layout.fs_hz, layout.wake_delay_s, layout.n_rx,
                   layout.sound_speed_mps, front_end.response if front_end else None,
                   front_end.measured_gain if front_end else None,
                   front_end.noise_ratio if front_end else 1.0)

    def samples_for_distance(self, distance_m: float) -> int:
        """A distance expressed in lags on this compressor's grid (at least 1)."""
        return max(1, round(distance_m * self.fs_hz / self.sound_speed_mps))

    def _check(self, windows: np.ndarray) -> np.ndarray:
        w = np.asarray(windows, dtype=float)
        if w.shape[-1] != self.n_rx:
            raise ValueError(
                f"window length = {w.shape[-1]} samples is not allowed: this set-up expects "
                f"{self.n_rx} samples ({self.n_rx / self.fs_hz * 1e3:g} ms at {self.fs_hz:g} S/s)."
            )
        return w

    def correlate(self, windows: np.ndarray) -> np.ndarray:
        """Real correlation R over the lag axis, for one window (n_rx,) or a batch (n, n_rx)."""
        import scipy.fft

        w = self._check(windows)
        spec = scipy.fft.rfft(w, self.nfft, axis=-1)
        spec *= self._ref_rfft
        return self._on_lags(scipy.fft.irfft(spec, self.nfft, axis=-1, overwrite_x=True))

    def correlate_analytic(self, windows: np.ndarray) -> np.ndarray:
        """Complex correlation with the analytic chirp: real part R, modulus the envelope."""
        import scipy.fft

        w = self._check(windows)
        spec = scipy.fft.fft(w, self.nfft, axis=-1)
        spec *= self._ref_fft
        return self._on_lags(scipy.fft.ifft(spec, self.nfft, axis=-1, overwrite_x=True))

    def profile(self, window: np.ndarray) -> DistanceProfile:
        w = self._check(window)
        if w.ndim != 1:
            raise ValueError(f"window shape = {w.shape} is not allowed: profile() takes one.")
        return DistanceProfile(self, w, self.correlate_analytic(w))

    def segment(self, lags: np.ndarray, factored: bool = False) -> np.ndarray:
        """The reference as the window would hear it at these (fractional) lags: (L, n_rx).

        Closed form, so a delay between samples is exact: u(T_A + (k - lag) / fs), the chirp
        through the known front end, zero outside the chirp. factored=True takes the carrier
        from per-sample and per-lag factors (_carrier), for the fits' inner loops: a third of
        the time, as accurate as the direct formula (~1e-12 rad) but rounded otherwise. The
        default keeps the direct formula's last bits, which a finite difference of segments
        (estimator_study's Cramer-Rao crest bound) magnifies into 1e-4 of its result.
        """
        return self._segment(lags, derivative=False, factored=factored)[0]

    def segment_with_derivative(self, lags: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """segment(lags, factored=True) and its exact derivative with respect to the lag, for
        the fits."""
        u, du = self._segment(lags, derivative=True, factored=True)
        assert du is not None
        return u, du

    def _segment(self, lags: np.ndarray, derivative: bool, factored: bool
                 ) -> tuple[np.ndarray, np.ndarray | None]:
        lags = np.atleast_1d(np.asarray(lags, dtype=float))
        t = self.wake_delay_s + (np.arange(self.n_rx)[None, :] - lags[:, None]) / self.fs_hz
        carrier = (np.where(self.chirp.support(t), self._carrier(lags), 0.0) if factored
                   else self.chirp.analytic(t))
        f = self.chirp.instantaneous_frequency_hz(t)
        grid, table, table_slope = self._front_end_table
        # Every complex product below has named operands: numpy computes a product whose
        # operand is a large temporary in that temporary's place, by another loop with other
        # rounding, so a window's segment would depend on how many lags were asked with it.
        response = None if self.front_end is None else np.interp(f, grid, table)
        u = carrier if response is None else carrier * response
        if not derivative:
            return u, None
        # d/dlag = -(1/fs) d/dt, and d/dt of exp(j phase) H(f(t)) = j 2 pi f u + rate H' carrier
        rotation = 2j * np.pi * f
        du = rotation * u
        if self.front_end is not None:
            slope = self.chirp.rate_hz_per_s * np.interp(f, grid, table_slope)
            du = du + slope * carrier
        # -du / fs as numpy's complex division by fs + 0j computes it, bit for bit (the real
        # and imaginary parts times 1 / fs), without that loop's tenth of a segment's time
        return u, (du.view(float) * (-1.0 / self.fs_hz)).view(complex)

    @cached_property
    def _sample_carrier(self) -> tuple[int, np.ndarray]:
        """_carrier's table: exp(j phase(T_A + k / fs)) for each sample k of the window, and
        the length of the runs its per-lag factors cover (about sqrt(n_rx))."""
        tau = self.wake_delay_s + np.arange(self.n_rx) / self.fs_hz
        return math.isqrt(self.n_rx - 1) + 1, np.exp(1j * self.chirp.phase(tau))

    def _carrier(self, lags: np.ndarray) -> np.ndarray:
        """exp(j phase(t)) at t = tau_k - sigma (tau_k = T_A + k / fs, sigma = lag / fs) for
        each lag (L,) and sample k, without a complex exp per sample (the most of a segment's
        time): the phase is quadratic, phase(tau_k - sigma) = phase(tau_k) + b + w k with
        b = -2 pi sigma (f(T_A) - rate sigma / 2) and w = -2 pi rate sigma / fs, so with
        k = runs q + r the carrier is the sample's table times exp(j (b + w r)) times
        exp(j w runs q): about 2 sqrt(n_rx) exps per lag. Each term is computed directly,
        not as a power, so the phase keeps the absolute error of the direct formula
        (~1e-12 rad on its thousands of radians: about 1e-15 m). Zero outside the chirp is
        the caller's (support)."""
        runs, table = self._sample_carrier
        chirp = self.chirp
        sigma = lags / self.fs_hz
        f_wake = chirp.f_start_hz + chirp.rate_hz_per_s * self.wake_delay_s
        b = -2.0 * np.pi * sigma * (f_wake - 0.5 * chirp.rate_hz_per_s * sigma)
        w = (-2.0 * np.pi * chirp.rate_hz_per_s / self.fs_hz) * sigma
        blocks = -(-self.n_rx // runs)
        within = np.exp(1j * (b[:, None] + w[:, None] * np.arange(runs)))
        across = np.exp(1j * (w[:, None] * (runs * np.arange(blocks))))
        product = across[:, :, None] * within[:, None, :]
        steps = product.reshape(len(lags), blocks * runs)[:, :self.n_rx]
        return steps * table

    @cached_property
    def _front_end_table(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """H(f) and dH/df on a 1 Hz grid over the chirp's band: segment() runs inside every
        fit's loop, and linear interpolation there is exact to about 1e-8 of |H|."""
        lo, hi = sorted((self.chirp.f_start_hz, self.chirp.f_stop_hz))
        grid = np.arange(lo - 2.0, hi + 3.0, 1.0)
        table = np.ones(grid.size, complex) if self.front_end is None else self.front_end(grid)
        return grid, table, np.gradient(table, grid)

    def quadrature_envelope(self, window: np.ndarray, lags: np.ndarray) -> np.ndarray:
        """Exact envelope at the given lags: the norm of the window's projection on the chirp.

        |R| of the analytic correlation carries a small error where the window's negative
        frequencies leak in (up to 3 mm on the peak); projecting on span{cos, sin} of the
        reference segment with its own Gram matrix removes it, so a noise-free echo peaks at
        its true delay exactly.
        """
        bc, bs, gcc, gss, gcs = self._projections(window, lags)
        det = gcc * gss - gcs * gcs
        with np.errstate(divide="ignore", invalid="ignore"):
            energy = (gss * bc * bc - 2 * gcs * bc * bs + gcc * bs * bs) / det
        return np.sqrt(np.where(det > 0, np.maximum(energy, 0.0), 0.0))

    def complex_amplitude(self, window: np.ndarray, lags: np.ndarray) -> np.ndarray:
        """Least-squares c with window ~ Re(c u(t - lag)) at each lag (0 where u vanishes).

        For a lone echo at its true delay the phase of c is what the room and transducers add
        beyond the known front end: zero in the simulated rooms, a calibration constant on
        hardware. The carrier-phase refinement reads it.
        """
        bc, bs, gcc, gss, gcs = self._projections(window, lags)
        det = gcc * gss - gcs * gcs
        with np.errstate(divide="ignore", invalid="ignore"):
            a = np.where(det > 0, (gss * bc - gcs * bs) / det, 0.0)
            b = np.where(det > 0, (gcs * bc - gcc * bs) / det, 0.0)
        return a + 1j * b

    def _projections(self, window: np.ndarray, lags: np.ndarray) -> tuple[np.ndarray, ...]:
        """Window (n_rx,) at lags (m,), or a batch: windows (n, n_rx), each at its lags (n, m)
        (quadrature_envelope and complex_amplitude then return (n, m))."""
        lags = np.asarray(lags, dtype=float)
        z = self.segment(lags.reshape(-1), factored=True).reshape(*lags.shape, self.n_rx)
        cos, sin = z.real, z.imag
        if np.ndim(window) == 1:
            return (cos @ window, sin @ window, np.einsum("ij,ij->i", cos, cos),
                    np.einsum("ij,ij->i", sin, sin), np.einsum("ij,ij->i", cos, sin))
        w = np.asarray(window)[:, :, None]
        return ((cos @ w)[..., 0], (sin @ w)[..., 0], np.einsum("nij,nij->ni", cos, cos),
                np.einsum("nij,nij->ni", sin, sin), np.einsum("nij,nij->ni", cos, sin))


@lru_cache(maxsize=16)
def cached_compressor(layout: CompressorLayout) -> PulseCompressor:
    """One compressor per layout and process (the worker jobs of a study or a replay share it,
    and with it the per-compressor tables the estimators cache: see dechirp.cached_dechirper).
    A compressor holds no per-window state, so sharing it changes no result."""
    return PulseCompressor.from_layout(layout)


@dataclass(frozen=True)
class DistanceProfile:
    """One window's compression result on the distance axis."""

    compressor: PulseCompressor
    window: np.ndarray
    analytic: np.ndarray

    @property
    def distance_m(self) -> np.ndarray:
        return self.compressor.distance_m

    @property
    def correlation(self) -> np.ndarray:
        """The real correlation R (the authors' xcorr)."""
        return self.analytic.real

    @cached_property
    def magnitude(self) -> np.ndarray:
        """|R|, what every estimator of the paper works on."""
        return np.abs(self.analytic.real)

    @cached_property
    def envelope(self) -> np.ndarray:
        """The analytic envelope |R + j H(R)|."""
        return np.abs(self.analytic)
