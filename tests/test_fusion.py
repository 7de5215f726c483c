"""Fusion of a point's repeated windows (labapp.ranging.fusion), against independent truth:
windows simulated in closed form at known fractional trigger instants."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from labapp.acoustics.noise import add_noise
from labapp.ranging import PulseCompressor, estimate_distances
from labapp.ranging.estimators import default_runs
from labapp.ranging.fusion import MAX_SHIFT_SAMPLES, align
from labapp.simulate.scene import FS_HZ, Scene, paper_grid

RUNS = default_runs(("adaptive", "maximum"))


@pytest.fixture(scope="module")
def scene() -> Scene:
    return Scene("physical", 0.3)


def _windows(scene: Scene, receiver: np.ndarray, shifts: np.ndarray) -> np.ndarray:
    """Noise-free windows whose triggers fired `shifts` samples after the nominal instant."""
    t = scene.sample_times_s()
    ch = scene.channel()
    return np.array([ch.windows(receiver[None, :], t + s / FS_HZ)[0] for s in shifts])


def _comp(scene: Scene) -> PulseCompressor:
    return scene.processing(()).compressor()


def test_identical_windows_fuse_to_the_single_window_estimate(scene: Scene) -> None:
    comp = _comp(scene)
    receivers = paper_grid().xyz()[::97]
    clean = scene.clean_windows(receivers)
    noisy = add_noise(clean, 20.0, np.random.default_rng(5))
    single = estimate_distances(comp, noisy, RUNS)
    for i, window in enumerate(noisy):
        alignment = align(comp, np.stack([window] * 3))
        fused = alignment.fused()
        assert fused.coherent
        np.testing.assert_allclose(alignment.shifts, 0.0, atol=1e-4)
        fused_m = estimate_distances(comp, fused.window, RUNS)
        for label, values in single.items():
            d = fused.distance_m(float(fused_m[label][0]), np.full(3, values[i]), comp)
            assert d == pytest.approx(values[i], abs=1e-6), label


@pytest.mark.parametrize("shifts", [(0.0, 0.37, -0.61), (0.0, 1.0, -0.25), (0.2, -0.8, 0.05)])
def test_alignment_recovers_injected_sub_sample_shifts(scene: Scene, shifts: tuple) -> None:
    comp = _comp(scene)
    injected = np.array(shifts)
    for receiver in paper_grid().xyz()[[0, 215, 599]]:
        clean = _windows(scene, receiver, injected)
        exact = align(comp, clean)
        np.testing.assert_allclose(exact.shifts, injected - injected[0], atol=0.003)
        noisy = align(comp, add_noise(clean, 20.0, np.random.default_rng(1)))
        np.testing.assert_allclose(noisy.shifts, injected - injected[0], atol=0.05)
        assert exact.fused().coherent and noisy.fused().coherent


def _cost(window: np.ndarray, reference: np.ndarray) -> Callable[[float], float]:
    """The alignment's cost computed directly: the mean squared difference between the
    window's own quintic spline shifted by e and the reference, over the inner samples."""
    from scipy.interpolate import make_interp_spline

    n = np.arange(window.size)
    spline = make_interp_spline(n, window, k=5)
    return lambda e: float(np.mean((spline(n[2:-2] - e) - reference[2:-2]) ** 2))


def test_the_shifts_are_brents_minima_of_the_same_cost(scene: Scene) -> None:
    """The polynomial minimisation finds what Brent's bounded method (scipy) finds on the
    directly computed cost, and its cost is that cost: for shifts inside a sample span,
    across the whole-sample edges and beyond the search bound (then the bound itself)."""
    from scipy.interpolate import make_interp_spline
    from scipy.optimize import minimize_scalar

    from labapp.ranging.fusion import _fit_shifts

    rng = np.random.default_rng(3)
    injected = np.array([0.0, 0.37, -0.61, 1.0, -1.0, 1.45, 2.4, -3.0, 0.999])
    for receiver in paper_grid().xyz()[[0, 333]]:
        windows = add_noise(_windows(scene, receiver, injected), 20.0, rng)
        shifts, costs = _fit_shifts(make_interp_spline(np.arange(windows.shape[1]),
                                                       windows[1:].T, k=5), windows[0])
        for k, window in enumerate(windows[1:]):
            cost = _cost(window, windows[0])
            brent = minimize_scalar(cost, bounds=(-MAX_SHIFT_SAMPLES, MAX_SHIFT_SAMPLES),
                                    method="bounded", options={"xatol": 1e-7})
            assert shifts[k] == pytest.approx(brent.x, abs=1e-6)
            assert costs[k] == pytest.approx(cost(shifts[k]), rel=1e-9)
            assert costs[k] <= brent.fun * (1 + 1e-9)
        assert list(np.abs(shifts[5:7])) == [MAX_SHIFT_SAMPLES] * 2  # 2.4 and -3 samples


def test_fused_distance_is_that_of_the_mean_trigger_instant(scene: Scene) -> None:
    """Jittered noise-free windows fuse to the estimate of one window triggered at their mean
    instant (simulated directly), whichever window the fusion's clock is taken from."""
    comp = _comp(scene)
    rng = np.random.default_rng(2)
    for receiver in paper_grid().xyz()[::151]:
        shifts = rng.uniform(-0.5, 0.5, 3)
        fused = align(comp, _windows(scene, receiver, shifts)).fused()
        at_mean = _windows(scene, receiver, np.array([shifts.mean()]))
        truth = estimate_distances(comp, at_mean, RUNS[:1])[RUNS[0].label][0]
        got = estimate_distances(comp, fused.window, RUNS[:1])[RUNS[0].label][0]
        d = fused.distance_m(float(got), np.full(3, np.nan), comp)
        assert d == pytest.approx(truth, abs=5e-5)  # 50 um: 0.03 samples


@pytest.mark.parametrize("jitter", [0.0, 1.0])
def test_three_windows_narrow_the_noise_by_sqrt3(scene: Scene, jitter: float) -> None:
    """At 40 dB, at receivers where the carrier crest is always right (checked: no estimate
    a carrier half-period from another; some receivers of this room slip a crest even at
    40 dB, and a slip is no noise), the spread of the estimates is noise (and trigger jitter
    of up to one sample, uniform over +-jitter/2): averaging three independent windows
    narrows it by about sqrt(3) (the spread of a point's estimates about their own mean,
    pooled over the receivers)."""
    comp = _comp(scene)
    rng = np.random.default_rng(3)
    receivers = paper_grid().xyz()[[33, 140, 377, 455, 521]]
    draws = 24
    label = RUNS[0].label
    single, fused = [], []
    for receiver in receivers:
        windows = [_windows(scene, receiver, rng.uniform(-jitter / 2, jitter / 2, 3)
                            if jitter else np.zeros(3)) for _ in range(draws)]
        noisy = add_noise(np.array(windows), 40.0, rng)
        per_window = estimate_distances(comp, noisy.reshape(-1, noisy.shape[-1]), RUNS[:1])[
            label].reshape(draws, 3)
        fusions = [align(comp, w).fused() for w in noisy]
        assert all(f.coherent for f in fusions)
        got = estimate_distances(comp, np.array([f.window for f in fusions]), RUNS[:1])[label]
        point = np.array([f.distance_m(g, p, comp) for f, g, p in zip(fusions, got, per_window,
                                                                         strict=True)])
        assert np.ptp(per_window) < 2.5e-3  # no crest slip: noise (and jitter) alone
        single.append(per_window.ravel() - per_window.mean())
        fused.append(point - point.mean())
    ratio = np.std(np.concatenate(single)) / np.std(np.concatenate(fused))
    assert 1.45 < ratio < 2.05, ratio  # sqrt(3) = 1.73; 120 fused draws: about +-9 %


def test_windows_that_do_not_match_fall_back_to_the_median(scene: Scene) -> None:
    comp = _comp(scene)
    grid = paper_grid().xyz()
    rng = np.random.default_rng(4)
    here = _windows(scene, grid[100], np.zeros(3))
    elsewhere = _windows(scene, grid[101], np.zeros(1))  # 10 cm away
    burst = here[2].copy()
    burst[60:76] = rng.uniform(-1, 1, 16) * np.abs(here).max()
    for windows in (np.stack([here[0], here[1], elsewhere[0]]),
                    np.stack([here[0], here[1], burst])):
        noisy = add_noise(windows, 20.0, rng)
        alignment = align(comp, noisy)
        assert not alignment.fused().coherent
        assert alignment.fused(2).coherent  # the first two still match
        per_window = np.array([1.0, 1.2, 5.0])
        assert alignment.fused().distance_m(0.0, per_window, comp) == 1.2


def test_shift_beyond_the_bound_is_not_coherent(scene: Scene) -> None:
    comp = _comp(scene)
    windows = _windows(scene, paper_grid().xyz()[300], np.array([0.0, MAX_SHIFT_SAMPLES + 1.0]))
    assert not align(comp, windows).fused().coherent


def test_one_window_is_its_own_fusion(scene: Scene) -> None:
    comp = _comp(scene)
    window = scene.clean_windows(paper_grid().xyz()[:1])
    fused = align(comp, window).fused()
    assert fused.coherent and fused.windows == 1 and fused.offset_lags == 0.0
    np.testing.assert_array_equal(fused.window, window[0])
    assert math.isnan(align(comp, np.stack([window[0]] * 2)).fused(1).distance_m(
        math.nan, np.array([math.nan]), comp))
    with pytest.raises(ValueError, match="k = 3 is not allowed"):
        align(comp, window).fused(3)


# Far points of the paper's room (3.0 to 3.4 m from the speaker) where, in a 1.5 ms window,
# the pencil with the order tuned on 1 ms windows puts the first path 33 to 54 mm late even
# without noise (its unmodelled echoes pull it), 4 to 6 carrier crests (docs/calibration.md)
FAR_POINTS = np.array([[x, y, 1.0] for x in (4.4, 4.7, 5.0, 5.3, 5.6) for y in (3.2, 3.5, 3.8)])


def test_fused_long_windows_of_far_points_land_on_the_right_crest() -> None:
    """Three jittered noise-free 1.5 ms windows at each of 15 far points (3.8 to 4.9 m from
    the speaker), fused: `adaptive` (its pencil's order scaled with the window) lands within
    1 mm of the geometric distance at most of them, the tuned order alone at a third; where
    the scaled order slips a crest, the tuned one slips at least as far. (At 20 C and 50 %
    RH: at another sound speed the same points hear other parts of the band, and the crest
    choice at 4 m from a fixed set of points is a draw: the share is what holds.)"""
    from labapp.ranging.pencil import PencilParams, locate_pencil

    scene = Scene("physical", 0.3, window_s=1.5e-3)
    comp = _comp(scene)
    truth = scene.distances_m(FAR_POINTS)
    fusions = [align(comp, _windows(scene, p, np.array([0.0, 0.4, -0.5]))).fused()
               for p in FAR_POINTS]
    assert all(f.coherent for f in fusions)
    windows = np.array([f.window for f in fusions])
    got = estimate_distances(comp, windows, RUNS[:1])[RUNS[0].label]
    fused = np.abs(np.array([f.distance_m(float(g), np.full(3, np.nan), comp)
                             for f, g in zip(fusions, got, strict=True)]) - truth)
    tuned = np.abs(locate_pencil(windows, comp, [PencilParams()])[0] * (
        comp.sound_speed_mps / comp.fs_hz) + np.array([f.offset_lags for f in fusions]) * (
        comp.sound_speed_mps / comp.fs_hz) - truth)
    assert np.mean(fused < 1e-3) >= 0.7
    assert np.mean(tuned < 1e-3) <= 0.4
    assert np.all(fused <= tuned + 1e-3)


def test_adaptive_keeps_the_tuned_pencil_up_to_1_ms() -> None:
    """The paper's 1 ms window (and shorter) keeps the order tuned on it, so every 1 ms
    result is as before; a 1.5 ms window fits half as many exponentials again."""
    from labapp.ranging.adaptive import pencil_params
    from labapp.ranging.pencil import PencilParams

    for window_s, order in ((0.5e-3, PencilParams().order), (1e-3, PencilParams().order),
                            (1.5e-3, 15), (2e-3, 20)):
        assert pencil_params(_comp(Scene("physical", 0.3, window_s=window_s))).order == order
