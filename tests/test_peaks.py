"""labapp.ranging.peaks is scipy's peak finding and not-a-knot spline, bit for bit."""

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.signal import find_peaks

from labapp.bench import synthetic_windows
from labapp.config import RangingConfig
from labapp.ranging import PulseCompressor
from labapp.ranging.estimators import envelope_knots
from labapp.ranging.peaks import peak_envelopes, peaks


@pytest.fixture(scope="module")
def profiles():
    comp = PulseCompressor.from_config(RangingConfig.paper())
    return np.abs(comp.correlate(synthetic_windows(comp, 40, seed=3)))


def odd_rows():
    rng = np.random.default_rng(0)
    return [rng.random(500), np.round(rng.random(800) * 5),  # plateaus and ties
            np.zeros(100), np.ones(3), np.abs(rng.standard_normal(6000)),
            np.array([0.0, 2.0, 2.0, 2.0, 1.0, 3.0, 3.0])]


@pytest.mark.parametrize("distance", [1, 5, 49, 196, 300])
def test_peaks_are_find_peaks(profiles, distance):
    for row in [*profiles, *odd_rows()]:
        expected, props = find_peaks(row, distance=distance, prominence=0.0)
        found, prominences = peaks(row, distance, prominences=True)
        np.testing.assert_array_equal(found, expected)
        np.testing.assert_array_equal(prominences, props["prominences"])
        np.testing.assert_array_equal(peaks(row, distance)[0],
                                      find_peaks(row, distance=distance)[0])


def test_envelopes_are_cubic_splines_to_the_bit(profiles):
    knots = [envelope_knots(row, 49) for row in profiles]
    n = profiles.shape[1]
    expected = np.array([CubicSpline(k, r[k])(np.arange(n))
                         for r, k in zip(profiles, knots, strict=True)])
    np.testing.assert_array_equal(peak_envelopes(profiles, knots), expected)


def test_any_knots_any_values_and_the_special_cases():
    rng = np.random.default_rng(1)
    rows = rng.random((120, 400)) * 10 ** rng.uniform(-3, 3, (120, 1))
    knots = [np.sort(rng.choice(np.arange(0, 400), [2, 3, 4, 5, 17, 60][i % 6],
                                replace=False)) for i in range(120)]
    expected = np.array([CubicSpline(k, r[k])(np.arange(400))
                         for r, k in zip(rows, knots, strict=True)])
    np.testing.assert_array_equal(peak_envelopes(rows, knots), expected)


def test_weighted_argmax_is_numpys_argmax_of_the_product(profiles):
    from labapp.ranging.estimators import exponential_window, linear_window, quadratic_window
    from labapp.ranging.peaks import block_maxima, weighted_argmax

    comp = PulseCompressor.from_config(RangingConfig.paper())
    rng = np.random.default_rng(2)
    n = profiles.shape[1]
    nan_row, inf_row = profiles[0].copy(), profiles[1].copy()
    nan_row[100], inf_row[5000] = np.nan, np.inf
    mag = np.vstack([profiles, np.zeros(n), np.round(rng.random(n) * 3), np.full(n, 2.0),
                     nan_row, inf_row])
    weights = [*(linear_window(comp, k) for k in (0.25, 0.5, 1.0, 2.0)),
               quadratic_window(comp, 1), quadratic_window(comp, -1),
               *(exponential_window(comp, a) for a in (0.99, 0.995, 0.999, 0.9995)),
               rng.standard_normal(n), -np.ones(n)]  # any sign, and negative throughout
    blocks = block_maxima(mag)
    for w in weights:
        np.testing.assert_array_equal(weighted_argmax(mag, w, blocks, block_maxima(w)),
                                      np.argmax(mag * w, axis=-1))
