"""The positioning core against independent truth: exact ranges, closed-form GDOP."""

import numpy as np
import pytest

from labapp.positioning.gdop import dop, robust_sigma
from labapp.positioning.solver import locate, minimum_ranges
from labapp.positioning.survey import horizontal_errors, solve_points

SPEAKERS = np.array([[0.1, 0.2, 2.4], [5.9, 0.3, 1.2], [5.8, 4.1, 2.2], [0.2, 4.0, 1.0]])


def _ranges(p: np.ndarray, anchors: np.ndarray = SPEAKERS) -> np.ndarray:
    return np.linalg.norm(anchors - p, axis=1)


@pytest.mark.parametrize("p", [(3.0, 2.0, 1.0), (0.7, 3.6, 1.0), (5.2, 0.6, 1.0)])
def test_exact_ranges_give_the_true_position_2d_and_3d(p):
    p = np.array(p)
    fix2 = locate(SPEAKERS, _ranges(p), z=p[2], f_scale=0.01)
    assert fix2.ok and fix2.dropped == ()
    np.testing.assert_allclose(fix2.xyz, p, atol=1e-9)
    fix3 = locate(SPEAKERS, _ranges(p), z=None, f_scale=0.01)
    np.testing.assert_allclose(fix3.xyz, p, atol=1e-7)


@pytest.mark.parametrize("bad", [0, 1, 2, 3])
def test_an_injected_outlier_range_is_dropped(bad):
    p = np.array([2.3, 1.4, 1.0])
    ranges = _ranges(p) + np.array([0.002, -0.001, 0.0, 0.001])
    ranges[bad] += 0.3  # a wrong lobe, 30 cm
    fix = locate(SPEAKERS, ranges, z=1.0, f_scale=0.005)
    assert fix.dropped == (bad,)
    assert np.hypot(*(fix.xyz - p)[:2]) < 0.005
    kept = locate(SPEAKERS, ranges, z=1.0, f_scale=1.0)  # a scale the outlier fits within
    assert kept.dropped == () and np.hypot(*(kept.xyz - p)[:2]) > 0.02


def test_no_range_is_dropped_without_redundancy():
    p = np.array([2.3, 1.4, 1.0])
    ranges = _ranges(p, SPEAKERS[:3])
    ranges[0] += 0.5
    fix = locate(SPEAKERS[:3], ranges, z=1.0, f_scale=0.005)
    assert fix.dropped == ()  # three circles: nothing to tell which one is wrong


def test_a_known_sound_speed_scale_is_recovered():
    p = np.array([1.9, 2.6, 1.0])
    true_scale = 343.2 / 339.8  # the receiver assumed a colder room
    ranges = _ranges(p) / true_scale
    fix = locate(SPEAKERS, ranges, z=1.0, solve_scale=True, f_scale=0.01)
    assert fix.scale == pytest.approx(true_scale, rel=1e-9)
    np.testing.assert_allclose(fix.xyz, p, atol=1e-8)
    unscaled = locate(SPEAKERS, ranges, z=1.0, f_scale=0.01)
    assert np.hypot(*(unscaled.xyz - p)[:2]) > 0.005  # what the scale costs when not solved


def test_too_few_ranges_fail_and_nan_ranges_are_left_out():
    p = np.array([3.0, 2.0, 1.0])
    ranges = _ranges(p)
    ranges[[0, 1]] = np.nan
    assert not locate(SPEAKERS, ranges, z=1.0).ok
    ranges = _ranges(p)
    ranges[1] = np.nan
    fix = locate(SPEAKERS, ranges, z=1.0)
    assert fix.ok and not fix.used[1] and fix.dropped == ()
    np.testing.assert_allclose(fix.xyz, p, atol=1e-9)
    assert minimum_ranges(2, True) == 4 and minimum_ranges(3, False) == 4


def test_gdop_of_a_symmetric_geometry_equals_its_closed_form():
    # N anchors evenly on a circle around the point, in its plane: H^T H = N/2 I (2-D),
    # so GDOP = 2 / sqrt(N); the six face centres of a cube around a point: H^T H = 2 I.
    p = np.array([[3.0, 2.0, 1.0]])
    for n in (3, 4, 7):
        angles = 2 * np.pi * np.arange(n) / n + 0.3
        anchors = np.column_stack([3 + 1.5 * np.cos(angles), 2 + 1.5 * np.sin(angles),
                                   np.ones(n)])
        gdop, hdop = dop(p, anchors, dims=2)
        assert gdop[0] == pytest.approx(2 / np.sqrt(n), rel=1e-12)
        assert hdop[0] == pytest.approx(gdop[0], rel=1e-12)
    cube = p + np.vstack([np.eye(3), -np.eye(3)])
    gdop, hdop = dop(p, cube, dims=3)
    assert gdop[0] == pytest.approx(np.sqrt(1.5), rel=1e-12)
    assert hdop[0] == pytest.approx(1.0, rel=1e-12)


def test_gdop_predicts_the_spread_of_noisy_fixes():
    rng = np.random.default_rng(1)
    p = np.array([2.0, 1.0, 1.0])
    sigma = 0.003
    fixes = np.array([locate(SPEAKERS, _ranges(p) + sigma * rng.standard_normal(4), z=1.0,
                             f_scale=1.0).xyz[:2] for _ in range(2000)])
    rms = np.sqrt(((fixes - p[:2]) ** 2).sum(axis=1).mean())
    _, hdop = dop(p[None], SPEAKERS, dims=2)
    assert rms == pytest.approx(hdop[0] * sigma, rel=0.06)


def test_collinear_anchors_have_infinite_dop_and_mad_sigma():
    anchors = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [2.0, 0.0, 1.0]])
    gdop, _ = dop(np.array([[1.5, 0.0, 1.0], [1.0, 0.0, 1.0]]), anchors, dims=2)
    assert np.isinf(gdop).all()  # in line with the anchors, and on one of them
    e = np.random.default_rng(0).standard_normal(100_000)
    assert robust_sigma(np.append(e, [50.0] * 100)) == pytest.approx(1.0, rel=0.02)


def _grid_ranges(seed: int, slips: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """A 10 x 7 grid at 1 m heard from SPEAKERS: 1 mm noise, and a fraction of the ranges a
    carrier period long (the estimators' commonest error)."""
    rng = np.random.default_rng(seed)
    xs, ys = np.meshgrid(np.linspace(1.0, 5.0, 10), np.linspace(1.0, 3.4, 7))
    pts = np.column_stack([xs.ravel(), ys.ravel(), np.ones(xs.size)])
    truth = np.linalg.norm(pts[:, None] - SPEAKERS[None], axis=2)
    noisy = truth + 0.001 * rng.standard_normal(truth.shape)
    noisy += 0.0086 * (rng.random(truth.shape) < slips)
    return pts, noisy


def test_one_room_scale_is_recovered_from_noisy_ranges_with_slips():
    pts, ranges = _grid_ranges(3)
    true_scale = 343.2 / 344.4  # the receivers assumed 22 C in a 20 C room
    survey = solve_points(SPEAKERS, ranges / true_scale, pts[:, 2], 0.001, solve_scale=True)
    assert survey.scale == pytest.approx(true_scale, abs=1e-4)
    right = solve_points(SPEAKERS, ranges, pts[:, 2], 0.001)
    p50 = np.median(horizontal_errors(survey.xyz, pts))
    assert p50 == pytest.approx(np.median(horizontal_errors(right.xyz, pts)), abs=3e-4)
    assert sum(len(d) for d in survey.dropped) >= 0.25 * 0.1 * ranges.size  # slips dropped


def test_the_scale_needs_dimensions_plus_two_ranges():
    pts, ranges = _grid_ranges(4)
    with pytest.raises(ValueError, match="at least 4 ranges"):
        solve_points(SPEAKERS[:3], ranges[:, :3], pts[:, 2], 0.001, solve_scale=True)


def test_a_fix_stays_in_the_room_where_its_mirror_fits_as_well():
    """Speakers almost in line along a wall: the mirror of a point across their line fits
    the ranges as well as the point does, but lies behind the wall. With the room's size the
    fix is the point itself, every time; without it, the solver lands on the mirror often
    (so the case does exercise the ambiguity)."""
    rng = np.random.default_rng(1)
    room = np.array([6.0, 4.0, 2.5])
    mirrored = {"room": 0, "no room": 0}
    for _ in range(300):
        anchors = np.array([[1.0, 0.4, 1.0], [3.0, 0.4, 1.0], [5.0, 0.4, 1.0]])
        anchors[:, 1] += rng.normal(0, 0.02, 3)
        truth = np.array([rng.uniform(1, 5), rng.uniform(0.9, 3.0), 1.0])
        ranges = np.linalg.norm(anchors - truth, axis=1) + rng.normal(0, 0.002, 3)
        for case, size in (("room", room), ("no room", None)):
            fix = locate(anchors, ranges, z=1.0, f_scale=0.002, room=size)
            assert fix.ok
            mirrored[case] += np.linalg.norm(fix.xyz - truth) > 0.2
            if size is not None:
                assert np.all((fix.xyz >= 0) & (fix.xyz <= room))
    assert mirrored["room"] == 0 and mirrored["no room"] > 10
