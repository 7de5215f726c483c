"""`labapp simulate fusion`: seeds per batch (the same numbers on one or two workers), the
alignment's error on the jitter it draws, its table's counts."""

from __future__ import annotations

import numpy as np

from labapp.geometry import Grid
from labapp.simulate.fusion_study import (
    fusion_runs,
    fusion_study,
    repeated_estimates,
)
from labapp.simulate.studies import StudyOptions

GRID = Grid.rectangle((3.0, 2.0), 0.5, 4, 2, 1.0)  # 8 microphones


def test_fusion_study_is_the_same_on_one_or_two_workers() -> None:
    one = fusion_study(StudyOptions(grid=GRID, workers=1, seed=3))
    two = fusion_study(StudyOptions(grid=GRID, workers=2, seed=3))
    assert one.data == two.data
    table = one.tables["fusion"]
    label = fusion_runs()[0].label
    assert table.loc[f"{label}, 1 window", "n"] == 24
    assert table.loc[f"{label}, fused 3", "n"] == 8 == table.loc[f"{label}, median of 3", "n"]
    assert one.data["coherent_fraction"] == 1.0
    assert one.data["shift_rms_error_samples"] < 0.05  # 20 dB, 12-bit
    other = fusion_study(StudyOptions(grid=GRID, workers=1, seed=4))
    assert other.data["estimators"] != one.data["estimators"]


def test_the_alignment_recovers_the_drawn_jitter() -> None:
    options = StudyOptions(grid=GRID, workers=1)
    scene = options.scene(0.3)
    got = repeated_estimates(scene, GRID.xyz(), fusion_runs()[:1], options, 4, 30.0, 1.0, 0,
                             "test")
    assert got.shift_error.shape == (8, 3) and got.coherent.shape == (8, 4)
    assert np.sqrt(np.mean(got.shift_error ** 2)) < 0.03
    # the fusion of the first window alone is that window's estimate
    label = fusion_runs()[0].label
    np.testing.assert_array_equal(got.fused[label][:, 0], got.per_window[label][:, 0])


def test_foreign_receiver_calibrated_points_are_left_out(monkeypatch) -> None:
    """Heard through a receiver labapp does not model, calibrated on 2 of the 8 points: the
    estimates run on a calibrated front end and the 2 points are not in the results."""
    import labapp.simulate.fusion_study as study
    from labapp.acoustics.receivers import RECEIVERS
    from labapp.ranging.calibration import CalibratedBandPass

    seen = []
    estimate = study._estimate

    def spy(processing, *args):
        seen.append(processing.front_end)
        return estimate(processing, *args)

    monkeypatch.setattr(study, "_estimate", spy)
    options = StudyOptions(grid=GRID, workers=1)
    scene = options.scene(0.3)
    truth = scene.distances_m(GRID.xyz())
    got = repeated_estimates(scene, GRID.xyz(), fusion_runs()[:1], options, 2, 20.0, 1.0, 0,
                             "test", receiver=RECEIVERS["butter8"], calibration_points=2)
    assert got.truth_m.size == 6 and set(got.truth_m) < set(truth)
    assert seen and all(isinstance(f, CalibratedBandPass) for f in seen)


def test_unknown_foreign_receiver_is_one_sentence() -> None:
    import pytest

    from labapp.errors import ConfigError

    with pytest.raises(ConfigError, match="foreign receiver = 'nope' is not allowed: known"):
        fusion_study(StudyOptions(grid=GRID, workers=1), receiver="nope")
