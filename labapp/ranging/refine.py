"""Sub-sample refinement of a picked peak.

An estimator's job is to choose the arrival (which lobe of the correlation); refinement then
locates that arrival between samples. Interpolating the picked crest of |R| alone cannot do
this: the carrier crests of one lobe differ in height by < 0.1 %, so the integer pick often sits
one or more carrier cycles (about 1 cm) off, and a parabola through it keeps that error. Instead
we climb the analytic envelope to the top of the picked lobe and fit a parabola to the exact
quadrature envelope there (PulseCompressor.quadrature_envelope): noise-free, that is exact to
well under a micrometre; with noise it is the unknown-phase delay estimate.
"""

from __future__ import annotations

import numpy as np

from labapp.ranging.compression import PulseCompressor

_SEARCH = 4  # lags either side of the envelope top where the exact envelope is evaluated


def climb(values: np.ndarray, index: int) -> int:
    """The local maximum reached by walking uphill from index."""
    last = values.size - 1
    while index < last and values[index + 1] > values[index]:
        index += 1
    while index > 0 and values[index - 1] > values[index]:
        index -= 1
    return index


def parabolic_offset(y_left: np.ndarray, y_mid: np.ndarray, y_right: np.ndarray
                     ) -> np.ndarray:
    """Vertex of the parabola through three equally spaced samples, in samples from the middle
    (0 where the samples are not convex upwards), elementwise for arrays of triples."""
    denom = y_left - 2.0 * y_mid + y_right
    with np.errstate(divide="ignore", invalid="ignore"):
        offset = np.clip(0.5 * (y_left - y_right) / denom, -0.5, 0.5)
    return np.where(denom >= 0.0, 0.0, offset)


def refine_index(comp: PulseCompressor, window: np.ndarray, envelope: np.ndarray,
                 index: int) -> float:
    """Fractional profile index of the top of the lobe that contains index."""
    top = climb(envelope, index)
    lo, hi = max(top - _SEARCH, 1), min(top + _SEARCH, envelope.size - 2)
    candidates = np.arange(lo, hi + 1)
    exact = comp.quadrature_envelope(window, comp.lags[candidates])
    best = int(candidates[np.argmax(exact)])
    left, mid, right = comp.quadrature_envelope(window, comp.lags[best - 1:best + 2])
    return best + float(parabolic_offset(left, mid, right))
