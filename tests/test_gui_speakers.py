"""The Analysis tab's heatmap of a multi-speaker session: one speaker's errors at a time."""

import numpy as np
import pytest

pytest.importorskip("PySide6")

from labapp.cli import main
from labapp.gui.analysis_view import AnalysisView
from labapp.replay import point_errors

EXTRA = [(0.5, 0.5, 1.5), (5.5, 0.6, 1.2)]


@pytest.fixture
def view(qtbot):
    v = AnalysisView()
    qtbot.addWidget(v)
    yield v
    v.stop()
    v.wait()


def test_the_heatmap_shows_the_speaker_picked(qtbot, view, small_setup, tmp_path):
    extra = "".join(f"[[extra_speakers]]\nposition_m = {list(p)}\n" for p in EXTRA)
    out = tmp_path / "three.labapp"
    assert main(["record", "--mock", "--config", str(small_setup(extra=extra)), "--out",
                 str(out)]) == 0
    view.open_session(out)
    qtbot.waitUntil(lambda: not view.is_busy(), timeout=120_000)
    assert not view.speaker_box.isHidden()
    assert [view.speaker_box.itemText(k) for k in range(view.speaker_box.count())] == [
        "heard from S1", "heard from S2", "heard from S3"]
    frame = view.sessions[view.current][1]
    label = view.estimator_box.currentText()
    for k in range(3):
        view.speaker_box.setCurrentIndex(k)
        mine = point_errors(frame[frame["speaker"] == k], view.labels)
        np.testing.assert_array_equal(view._points[label].to_numpy(), mine[label].to_numpy())
    view.heatmap_of.setCurrentText("fused per point")  # the fused points, per speaker too
    points = view.replays[view.current].points
    for k in range(3):
        view.speaker_box.setCurrentIndex(k)
        mine = point_errors(points[points["speaker"] == k], view.labels)
        np.testing.assert_array_equal(view._points[label].to_numpy(), mine[label].to_numpy())
    # the maps differ: each speaker hears the grid at its own distances
    assert not np.array_equal(point_errors(frame[frame["speaker"] == 1], view.labels)[label],
                              point_errors(frame[frame["speaker"] == 2], view.labels)[label])


def test_a_single_speaker_session_has_no_speaker_choice(qtbot, view, small_setup, tmp_path):
    out = tmp_path / "one.labapp"
    assert main(["record", "--mock", "--config", str(small_setup()), "--out", str(out)]) == 0
    view.open_session(out)
    qtbot.waitUntil(lambda: not view.is_busy(), timeout=120_000)
    assert view.speaker_box.isHidden()
    frame = view.sessions[view.current][1]
    label = view.estimator_box.currentText()
    np.testing.assert_array_equal(view._points[label].to_numpy(),
                                  point_errors(frame, view.labels)[label].to_numpy())
