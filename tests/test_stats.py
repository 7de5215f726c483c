import numpy as np
import pytest

from labapp.ranging.stats import cdf_points, error_table, summarize


def matlab_prctile(values, p):
    """MATLAB prctile: sorted values sit at percentages 100 (i - 0.5) / n, linear between."""
    v = np.sort(values)
    ranks = 100 * (np.arange(1, v.size + 1) - 0.5) / v.size
    return float(np.interp(p, ranks, v))


def test_percentiles_follow_matlab_prctile():
    rng = np.random.default_rng(5)
    errors = rng.exponential(0.1, 600)
    row = summarize(errors)
    assert row["p50"] == pytest.approx(matlab_prctile(errors, 50))
    assert row["p95"] == pytest.approx(matlab_prctile(errors, 95))
    assert row["p100"] == errors.max() and row["mean"] == pytest.approx(errors.mean())
    small = summarize(np.array([4.0, 1.0, 3.0, 2.0]))
    assert small["p50"] == 2.5 and small["p95"] == 4.0


def test_failed_estimates_are_counted_not_dropped():
    table = error_table({"a": np.array([1.0, np.nan, 1.5]), "b": np.array([np.nan] * 3)},
                        np.array([1.1, 2.0, 1.0]))
    assert table.loc["a", "n"] == 2 and table.loc["a", "n_failed"] == 1
    assert table.loc["a", "mean"] == pytest.approx(0.3)
    assert table.loc["b", "n"] == 0 and table.loc["b", "n_failed"] == 3
    assert np.isnan(table.loc["b", "p50"])
    errors, fraction = cdf_points(np.array([0.2, np.nan, 0.1, 0.3]))
    np.testing.assert_allclose(errors, [0.1, 0.2, 0.3])
    np.testing.assert_allclose(fraction, [0.25, 0.5, 0.75])
