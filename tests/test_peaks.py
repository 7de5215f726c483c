"""labapp.ranging.peaks is scipy's peak finding and not-a-knot spline, bit for bit."""

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.signal import find_peaks

from labapp.bench import synthetic_windows
from labapp.config import RangingConfig
from labapp.ranging import PulseCompressor
from labapp.ranging.estimators import envelope_knots
from labapp.ranging.peaks import local_maxima, peak_envelopes, peaks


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
        # from the local maxima found once (Profiles.maxima shares them among pickers)
        shared, shared_prominences = peaks(row, distance, True, maxima=local_maxima(row))
        np.testing.assert_array_equal(shared, expected)
        np.testing.assert_array_equal(shared_prominences, props["prominences"])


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


@pytest.mark.parametrize("failure", ["ImportError", "OSError", "missing"])
def test_the_loops_come_from_the_plain_import_when_their_file_fails_to_load(failure):
    """_peak_loops loads the extension from its file; where that fails for any reason (the
    loader raises ImportError or OSError, or no folder is found to look in) it imports the module by
    name, and the peaks are still find_peaks' (a fresh process: the loops load once)."""
    import subprocess
    import sys
    import textwrap

    code = textwrap.dedent(f"""
        import importlib.machinery, importlib.util, sys
        import numpy as np
        from labapp.ranging import peaks
        name = peaks._LOOPS
        if {failure!r} == "missing":
            plain = importlib.util.find_spec  # (the import system itself does not call it)
            importlib.util.find_spec = (
                lambda fullname, package=None:
                None if fullname == "scipy.signal" else plain(fullname, package))
        else:
            real = importlib.util.module_from_spec
            def failing(spec):
                if spec.name == name:
                    raise {failure}("will not load")
                return real(spec)
            importlib.util.module_from_spec = failing
        loops = peaks._peak_loops()
        assert loops is sys.modules[name] and "scipy.signal" in sys.modules, loops
        from scipy.signal import find_peaks
        row = np.abs(np.random.default_rng(0).standard_normal(3000))
        found, prominences = peaks.peaks(row, 49, prominences=True)
        expected, props = find_peaks(row, distance=49, prominence=0.0)
        assert np.array_equal(found, expected)
        assert np.array_equal(prominences, props["prominences"])
    """)
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
