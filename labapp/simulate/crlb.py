"""Cramer-Rao bounds on the delay of a known waveform in white noise (Kay 1993, ch. 3).

With s(t; tau) the received window, var(tau) >= sigma^2 / sum (ds/dtau)^2 when only the delay
is unknown: the RMS frequency is about the carrier, sub-millimetre at moderate SNR. With the
carrier phase (and amplitude) unknown too, the Fisher information of the delay loses its
projection on the phase direction and only the in-window bandwidth (667 Hz / sqrt 12) is
left: centimetres. Between the two lies the cycle-slip regime.
"""

from __future__ import annotations

import numpy as np


def delay_crlb_s(analytic: np.ndarray, analytic_dt: np.ndarray, sigma: float
                 ) -> tuple[float, float]:
    """Standard-deviation bounds (seconds) on the delay: (known phase, unknown phase).

    analytic: complex window u (real part = the signal), analytic_dt: du/dt at the samples.
    The model is s = A Re(exp(j theta) u(t - tau)) at A = 1, theta = 0.
    """
    d_tau = -analytic_dt.real
    d_theta = -analytic.imag
    d_amp = analytic.real
    known = sigma / np.sqrt(np.sum(d_tau**2))
    jac = np.stack([d_tau, d_theta, d_amp], axis=1)
    fisher = jac.T @ jac / sigma**2
    unknown = np.sqrt(np.linalg.inv(fisher)[0, 0])
    return float(known), float(unknown)
