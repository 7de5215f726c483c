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
