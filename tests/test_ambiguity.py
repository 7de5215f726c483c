"""Crest (integer) ambiguity resolution against an analytic case: known positions, ranges
with injected whole-crest slips and noise."""

import numpy as np
import pytest

from labapp.positioning.ambiguity import Crests, Sigmas, resolve, search_scale
from labapp.positioning.survey import Phase, horizontal_errors, solve_points

SPEAKERS = np.array([[3.0, 0.4, 1.0], [4.5, 0.4, 1.5], [5.6, 1.0, 1.0], [2.5, 3.6, 1.2]])
CRESTS = Crests(45e3, -20e3 / 0.03, 0.0285 + 0.5 * 293 / 196e3, 343.2)  # 1.5 ms window
FINE, COARSE = 2e-4, 0.008  # 0.2 mm within a crest; slips of -1, 0, 1 crest: ~8 mm


def _slipped(rng: np.random.Generator, p: np.ndarray, anchors: np.ndarray = SPEAKERS,
             max_slip: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """True ranges from p plus FINE noise plus -max_slip..max_slip whole crests, and the slips."""
    truth = np.linalg.norm(anchors - p, axis=1)
    slips = rng.integers(-max_slip, max_slip + 1, len(anchors))
    return truth + FINE * rng.standard_normal(len(anchors)) + slips * CRESTS.spacing_m(truth), slips


def test_crest_spacing_is_the_speed_over_the_chirps_frequency_when_heard():
    # a range of 343.2 * 10 ms left the speaker 10 ms before mid-window: 28.5 + 0.747 - 10 ms
    t = 0.0285 + 0.5 * 293 / 196e3 - 0.010
    assert CRESTS.spacing_m(np.array([3.432]))[0] == pytest.approx(343.2 / (45e3 - 20e3 / 0.03 * t))


def test_slipped_ranges_are_made_whole_to_the_noise():
    fixed = 0
    for seed in range(8):
        rng = np.random.default_rng(seed)
        p = np.array([3.0 + 2.6 * rng.random(), 2.0 + 1.6 * rng.random(), 1.0])
        ranges, slips = _slipped(rng, p)
        start = p[:2] + rng.normal(0.0, COARSE, 2)  # a float fix off by the envelope's error
        res = resolve(SPEAKERS, ranges, CRESTS.spacing_m(ranges), 1.0, start,
                      Sigmas(FINE, COARSE))
        np.testing.assert_array_equal(res.crests, -slips)
        assert np.hypot(*(res.xy - p[:2])) < 5 * FINE  # the noise's level, not a crest's
        fixed += res.fixed
    assert fixed >= 5  # the others are flagged: a second integer set fits almost as well


def test_an_ambiguous_geometry_is_flagged():
    # four speakers almost in line with the point: a range's crest moves the fix along the line
    # and every integer set fits; the ratio test must not pass it
    line = np.array([[0.5, 2.0, 1.0], [1.0, 2.01, 1.0], [1.5, 1.99, 1.0], [2.0, 2.0, 1.0]])
    rng = np.random.default_rng(7)
    p = np.array([4.0, 2.0, 1.0])
    ranges, _ = _slipped(rng, p, line, max_slip=1)
    res = resolve(line, ranges, CRESTS.spacing_m(ranges), 1.0, p[:2] + 0.01,
                  Sigmas(FINE, COARSE))
    assert not res.fixed and res.ratio < 2.0


def test_the_room_scale_is_searched_where_the_ranges_are_made_whole():
    rng = np.random.default_rng(3)
    pts = np.column_stack([3.0 + 2.6 * rng.random(12), 2.0 + 1.6 * rng.random(12), np.ones(12)])
    ranges = np.array([_slipped(rng, p)[0] for p in pts])
    true_scale = 343.2 / 344.4  # the receivers assumed 22 C in a 20 C room
    scales = true_scale * (1 + np.linspace(-0.004, 0.004, 41))
    found = search_scale(SPEAKERS, ranges / true_scale, CRESTS.spacing_m(ranges) / true_scale,
                         pts[:, 2], pts[:, :2] + 0.01, Sigmas(FINE, COARSE), scales)
    assert found == pytest.approx(true_scale, abs=2.1e-4 * true_scale)  # one step of 0.02 %


def test_solve_points_with_phase_makes_slipped_grids_whole():
    rng = np.random.default_rng(5)
    pts = np.column_stack([3.0 + 2.6 * rng.random(20), 2.0 + 1.6 * rng.random(20), np.ones(20)])
    ranges = np.array([_slipped(rng, p)[0] for p in pts])
    phase = Phase(CRESTS, Sigmas(FINE, COARSE))
    whole = solve_points(SPEAKERS, ranges, pts[:, 2], COARSE, phase=phase)
    float_fix = solve_points(SPEAKERS, ranges, pts[:, 2], COARSE)
    err = horizontal_errors(whole.xyz, pts)
    assert whole.resolved.mean() >= 0.8
    assert np.all(err[whole.resolved] < 5 * FINE)
    assert np.median(horizontal_errors(float_fix.xyz, pts)) > 10 * np.median(err)
