"""Estimators hold no hidden state: fits are shared through an explicit per-batch FitCache, the
per-layout tables are cached on the frozen CompressorLayout's compressor, and nothing else."""

from __future__ import annotations

import pickle

import numpy as np

from labapp.acoustics.transducers import BandPass
from labapp.config import RangingConfig
from labapp.ranging import PulseCompressor, default_runs, estimate_distances
from labapp.ranging.adaptive import AdaptiveParams, locate_adaptive
from labapp.ranging.compression import CompressorLayout, cached_compressor
from labapp.ranging.fits import FitCache
from labapp.ranging.multipath import MultipathParams, locate_multipath
from labapp.ranging.pencil import PencilParams, locate_pencil
from labapp.ranging.snr import window_snr_db
from labapp.waveforms import Chirp


def _windows(comp: PulseCompressor, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lags = rng.uniform(300, 1500, size=(n, 1)) + np.array([0.0, 140.0])
    echoes = np.stack([(comp.segment(row)[0] + 0.6 * comp.segment(row)[1]).real for row in lags])
    noise = rng.uniform(0.002, 0.3, size=(n, 1)) * rng.standard_normal((n, comp.n_rx))
    return echoes * 1e-3 / np.std(echoes) + noise * 1e-3


def test_adaptive_beside_its_branches_equals_adaptive_alone():
    """The replay runs every estimator on one batch, adaptive reusing the fits; alone it
    computes them itself: the same numbers either way, to the bit."""
    comp = PulseCompressor(Chirp(), 196e3, 0.029, 196, 343.2, BandPass().response)
    windows = _windows(comp, 12, 3)
    together = estimate_distances(comp, windows,
                                  default_runs(("adaptive", "multipath", "dechirp-pencil")))
    alone = estimate_distances(comp, windows, default_runs(("adaptive",)))
    np.testing.assert_array_equal(together["adaptive"], alone["adaptive"])
    again = estimate_distances(comp, windows, default_runs(("adaptive",)))
    np.testing.assert_array_equal(again["adaptive"], alone["adaptive"])


def test_a_fit_cache_computes_each_fit_once_per_batch():
    comp = PulseCompressor(Chirp(), 196e3, 0.029, 196, 343.2, BandPass().response)
    windows = _windows(comp, 8, 5)
    fits = FitCache()
    pencil = locate_pencil(windows, comp, [PencilParams()], fits)
    multipath = locate_multipath(windows, comp, [MultipathParams(),
                                                 MultipathParams(first_path_fraction=0.5)], fits)
    assert len(fits) == 2 * len(windows)  # the two multipath sets share one echo fit
    adaptive = locate_adaptive(windows, comp, [AdaptiveParams(), AdaptiveParams(6.0)], fits)
    assert len(fits) == 2 * len(windows)  # adaptive fitted nothing new
    high = window_snr_db(comp, windows) >= AdaptiveParams().switch_snr_db
    assert high.any() and (~high).any()
    np.testing.assert_array_equal(adaptive[0], np.where(high, pencil[0], multipath[0]))
    fresh = locate_adaptive(windows, comp, [AdaptiveParams()])  # its own cache: same numbers
    np.testing.assert_array_equal(fresh[0], adaptive[0])


def test_a_compressor_carries_no_cache_of_its_own():
    comp = PulseCompressor.from_config(RangingConfig.paper())
    estimate_distances(comp, _windows(comp, 2, 1))
    assert not hasattr(comp, "cached") and not hasattr(comp, "fresh")
    assert not any(isinstance(v, dict) for v in vars(comp).values())


def test_layout_is_a_frozen_hashable_description_of_the_compressor():
    config = RangingConfig.paper()
    layout = CompressorLayout.from_config(config, fs_hz=196_078.4, wake_delay_s=0.0291,
                                          sound_speed_mps=340.0)
    assert layout == pickle.loads(pickle.dumps(layout))
    assert hash(layout) == hash(CompressorLayout.from_config(
        config, fs_hz=196_078.4, wake_delay_s=0.0291, sound_speed_mps=340.0))
    assert layout.n_rx == round(config.timing.tau_rx_s * 196_078.4)
    built = PulseCompressor.from_layout(layout)
    direct = PulseCompressor.from_config(config, fs_hz=196_078.4, wake_delay_s=0.0291,
                                         sound_speed_mps=340.0)
    np.testing.assert_array_equal(built.reference, direct.reference)
    assert (built.n_rx, built.sound_speed_mps) == (direct.n_rx, direct.sound_speed_mps)
    banded = CompressorLayout(Chirp(), 196e3, 0.029, 196, 343.2, BandPass())
    assert cached_compressor(banded) is cached_compressor(
        CompressorLayout(Chirp(), 196e3, 0.029, 196, 343.2, BandPass()))  # equal, not same
