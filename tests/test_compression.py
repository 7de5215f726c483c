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


@pytest.mark.parametrize(("fs_hz", "n_rx", "front_end"), [
    (196e3, 196, False), (196_078.4, 196, True),  # a rate whose T_A fs is not whole
    (196e3, 392, False), (250e3, 101, True),  # runs of the factors that overrun the window
])
def test_the_factored_carrier_is_the_direct_formula(fs_hz, n_rx, front_end):
    """segment(lags, factored=True), the carrier from per-sample and per-lag factors, is the
    direct exp(j phase(t)) to its own rounding (~1e-12 rad), zero at the same samples, for
    lags anywhere (outside the chirp, on its edges, between samples); so is the segment
    the fits' derivative comes with. The direct formula's error is measured against the
    phase in extended precision (80 bits here, where numpy has them), and the factored
    one stays within a few times it."""
    from labapp.acoustics.transducers import BandPass

    response = BandPass().response if front_end else None
    comp = PulseCompressor(Chirp(), fs_hz, 0.029, n_rx, 343.2, response)
    rng = np.random.default_rng(5)
    edges = np.array([comp.lags[0], comp.lags[-1], 0.0, -comp.n_ref + 1.0, n_rx - 1.0])
    lags = np.concatenate([rng.uniform(comp.lags[0] - 50, comp.lags[-1] + 50, 300),
                           edges, edges + 1e-9, edges - 0.5, np.arange(-40.0, 40.0, 0.37)])
    direct = comp.segment(lags)
    factored = comp.segment(lags, factored=True)
    np.testing.assert_array_equal(factored == 0, direct == 0)
    assert np.max(np.abs(factored - direct)) < 1e-10
    np.testing.assert_array_equal(comp.segment_with_derivative(lags)[0], factored)
    # against the phase in extended precision, on the chirp without a front end
    plain = PulseCompressor(Chirp(), fs_hz, 0.029, n_rx, 343.2)
    ld = np.longdouble
    t = ld(0.029) + (np.arange(n_rx, dtype=ld)[None, :] - lags.astype(ld)[:, None]) / ld(fs_hz)
    chirp = plain.chirp
    cycles = ld(chirp.f_start_hz) * t + ld(0.5) * ld(chirp.rate_hz_per_s) * t * t
    radians = 2 * ld("3.14159265358979323846264338327950288") * (cycles - np.round(cycles))
    inside = plain.segment(lags) != 0
    exact = np.where(inside, np.cos(radians) + 1j * np.sin(radians), 0)
    direct_error = np.max(np.abs(plain.segment(lags) - exact))
    factored_error = np.max(np.abs(plain.segment(lags, factored=True) - exact))
    assert factored_error < max(3 * direct_error, 1e-14) < 1e-11


def test_a_factored_segment_does_not_depend_on_the_lags_asked_with_it():
    """Each lag's row is the same to the bit alone or among many (the fits rely on it: a
    window's steps must not depend on its batch)."""
    comp = PulseCompressor(Chirp(), 196e3, 0.029, 196, 343.2)
    lags = np.random.default_rng(6).uniform(-5800, 150, 700)
    together = comp.segment(lags, factored=True)
    u, du = comp.segment_with_derivative(lags)
    for i in (0, 1, 350, 699):
        np.testing.assert_array_equal(comp.segment(lags[i:i + 1], factored=True)[0],
                                      together[i])
        alone_u, alone_du = comp.segment_with_derivative(lags[i:i + 1])
        np.testing.assert_array_equal(alone_u[0], u[i])
        np.testing.assert_array_equal(alone_du[0], du[i])


def test_the_derivative_is_minus_the_time_derivative_over_fs_to_the_bit():
    """segment_with_derivative's du is -(d/dt u) / fs with the very bits numpy's complex
    division by fs gave (it multiplies by 1 / fs), though no complex division is made."""
    comp = PulseCompressor(Chirp(), 196e3, 0.029, 196, 343.2)
    lags = np.random.default_rng(7).uniform(-5800, 150, 50)
    u, du = comp.segment_with_derivative(lags)
    t = comp.wake_delay_s + (np.arange(comp.n_rx)[None, :] - lags[:, None]) / comp.fs_hz
    rotation = 2j * np.pi * comp.chirp.instantaneous_frequency_hz(t)
    d_dt = rotation * u
    np.testing.assert_array_equal(du, -d_dt / comp.fs_hz)
