import numpy as np
import pytest

from labapp.config import AcquisitionConfig, EnvironmentConfig, RangingConfig
from labapp.ranging import PulseCompressor
from labapp.waveforms import Chirp


def test_paper_layout_matches_the_authors_matlab_indices(paper_comp):
    comp = paper_comp
    assert comp.n_ref == 5881 and comp.n0 == 5684 and comp.n_rx == 196
    assert comp.paper_index[0] == 5684 and comp.paper_index[-1] == 11761
    # x = 5881 + d fs / c, so x = 5684 is d = -c tau_rx (one guard lag) and 11761 is c tau_tx
    np.testing.assert_allclose(comp.paper_index, 5881 + comp.distance_m * 196e3 / 340, atol=1e-9)
    assert comp.distance_m[-1] == pytest.approx(10.2)
    assert comp.distance_m[0] == pytest.approx(-197 * 340 / 196e3)


def test_correlation_equals_matlab_xcorr_of_the_zero_padded_record(paper_comp):
    """Independent implementation: the authors' 30 ms record, zero outside the window."""
    rng = np.random.default_rng(7)
    window = rng.standard_normal(196)
    record = np.zeros(5881)
    record[5684:5880] = window
    reference = Chirp().sampled(196e3)
    xcorr = np.correlate(record, reference, mode="full")  # index k <-> MATLAB x = k + 1
    ours = paper_comp.correlate(window)
    np.testing.assert_allclose(ours, xcorr[5683:11761], atol=1e-9)
    assert ours[0] == pytest.approx(0, abs=1e-9) and ours[-1] == pytest.approx(0, abs=1e-9)


def test_correlation_on_a_rate_that_does_not_divide_t_a_uses_the_receiver_clock():
    fs = 20e6 / 102  # what the USB-6212 gives for 196 kS/s
    cfg = RangingConfig(acquisition=AcquisitionConfig(ai_rate_hz=fs))
    comp = PulseCompressor.from_config(cfg)
    rng = np.random.default_rng(1)
    window = rng.standard_normal(comp.n_rx)
    lags = comp.lags[[0, 1, 500, 3000, -2, -1]]
    t = comp.wake_delay_s + np.arange(comp.n_rx) / fs
    direct = [window @ comp.chirp.real(t - m / fs) for m in lags]  # by the definition
    ours = comp.correlate(window)[np.searchsorted(comp.lags, lags)]
    np.testing.assert_allclose(ours, direct, atol=1e-9)
    np.testing.assert_allclose(comp.distance_m, comp.lags * cfg.sound_speed_mps / fs)


def test_analytic_correlation_real_part_is_the_correlation_and_batches_agree(paper_comp):
    rng = np.random.default_rng(2)
    windows = rng.standard_normal((5, 196))
    analytic = paper_comp.correlate_analytic(windows)
    np.testing.assert_allclose(analytic.real, paper_comp.correlate(windows), atol=1e-9)
    single = paper_comp.profile(windows[3])
    np.testing.assert_allclose(single.correlation, analytic[3].real, atol=1e-12)
    assert np.all(single.envelope >= single.magnitude - 1e-9)


def test_quadrature_envelope_peaks_at_the_true_delay(paper_comp, direct_path):
    d = 3.217
    window = direct_path(paper_comp, d)
    true_lag = d * 196e3 / 340
    lags = np.arange(int(true_lag) - 3, int(true_lag) + 4)
    env = paper_comp.quadrature_envelope(window, lags)
    assert lags[np.argmax(env)] == round(true_lag)
    assert env.max() == pytest.approx(np.linalg.norm(window), rel=1e-4)


def test_wrong_window_length_is_one_clear_sentence(paper_comp):
    with pytest.raises(ValueError, match=r"window length = 195 samples is not allowed.*196"):
        paper_comp.correlate(np.zeros(195))


def test_sound_speed_override_rescales_only_the_distance_axis():
    a = PulseCompressor.from_config(RangingConfig.paper())
    b = PulseCompressor.from_config(RangingConfig(environment=EnvironmentConfig(temperature_c=30)))
    np.testing.assert_array_equal(a.lags, b.lags)
    np.testing.assert_allclose(b.distance_m, a.distance_m * b.sound_speed_mps / 340.0)
