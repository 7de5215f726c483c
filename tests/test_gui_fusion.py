"""The Analysis tab's per-point fusion and calibration, and its heatmap of a
session of several speakers (one speaker's errors at a time), driven through its widgets."""

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("PySide6")

from labapp.cli import main
from labapp.gui.analysis_view import AnalysisView
from labapp.gui.plots import FUSED
from labapp.replay import (
    CALIBRATED,
    estimates,
    point_errors,
    point_estimates,
    replay_runs,
    statistics,
)
from labapp.session import calibration
from labapp.session.session import Session

LABEL = "adaptive"


def record(small_setup, tmp_path: Path, name: str, receiver: str = "model") -> Path:
    """A mock session of the 3 x 2 grid, two windows per point, heard through `receiver`."""
    config = small_setup(repetitions=2, extra=f'receiver = "{receiver}"', name=f"{name}.toml")
    out = tmp_path / f"{name}.labapp"
    assert main(["record", "--mock", "--config", str(config), "--out", str(out)]) == 0
    return out


@pytest.fixture
def view(qtbot):
    v = AnalysisView()
    qtbot.addWidget(v)
    yield v
    v.stop()
    v.wait()


def replay(qtbot, view: AnalysisView, path: Path) -> None:
    view.open_session(path)
    qtbot.waitUntil(lambda: not view.is_busy(), timeout=120_000)


def table_rows(widget) -> dict[str, list[str]]:
    """A table widget's rows by their first cell."""
    return {widget.item(r, 0).text(): [widget.item(r, c).text()
                                       for c in range(1, widget.columnCount())]
            for r in range(widget.rowCount())}


def test_the_per_point_table_is_the_headless_fusion(qtbot, view, small_setup, tmp_path):
    path = record(small_setup, tmp_path, "s")
    replay(qtbot, view, path)
    runs = replay_runs(None)
    labels = [r.label for r in runs]
    session = Session.load(path, windows=False)
    headless = statistics(point_estimates(session, estimates(session, runs), runs), labels)
    shown = statistics(view.replays["s"].points, labels)
    np.testing.assert_allclose(shown[["p50", "p95", "n"]].to_numpy(),
                               headless[["p50", "p95", "n"]].to_numpy())
    rows = table_rows(view.table)
    assert rows[LABEL][-3:] == [f"{headless.loc[LABEL, 'p50']:.4f}",
                                f"{headless.loc[LABEL, 'p95']:.4f}", "6"]
    assert set(rows) == set(labels)
    assert "6 points fused coherently, 0 fell back" in view.statistics_panel.fusion.text()
    assert view.progress.value() == view.progress.maximum()


def test_the_toggle_switches_the_heatmap_and_the_cdf_adds_fused_curves(qtbot, view,
                                                                       small_setup, tmp_path):
    replay(qtbot, view, record(small_setup, tmp_path, "t"))
    result = view.replays["t"]
    per_capture = point_errors(result.frame, result.labels)[LABEL].to_numpy()
    fused = point_errors(result.points, result.labels)[LABEL].to_numpy()
    assert not np.allclose(per_capture, fused)  # two windows averaged: another error
    np.testing.assert_allclose(view.heatmap.plot.args[0], per_capture)
    view.heatmap_of.setCurrentText("fused per point")
    np.testing.assert_allclose(view.heatmap.plot.args[0], fused)
    assert "fused windows" in view.heatmap.plot.args[2]
    view.heatmap_of.setCurrentText("per capture")
    np.testing.assert_allclose(view.heatmap.plot.args[0], per_capture)

    assert not any(k.endswith(FUSED) for k in view.cdf.plot.args[0])
    view.cdf_fused.setChecked(True)
    curves = view.cdf.plot.args[0]
    assert {k + FUSED for k in view.cdf_shown()} <= set(curves)
    np.testing.assert_allclose(curves[LABEL + FUSED],
                               np.abs(result.points[LABEL] - result.points["true_distance_m"]))


def test_the_drill_down_shows_the_fused_estimate_beside_the_windows(qtbot, view, small_setup,
                                                                   tmp_path):
    replay(qtbot, view, record(small_setup, tmp_path, "d"))
    result = view.replays["d"]
    view.drill_down(2)
    text = view.drill_label.text()
    fused = float(result.points.set_index("point").loc[2, LABEL])
    windows = result.frame[result.frame["point"] == 2][LABEL].to_numpy()
    assert f"{LABEL} fused (coherent) {fused:.5f} m" in text
    assert f"per window {windows[0]:.5f}, {windows[1]:.5f} m" in text


def test_a_calibration_adds_calibrated_choices_and_leaves_its_points_out(qtbot, view,
                                                                        small_setup, tmp_path):
    path = record(small_setup, tmp_path, "c", receiver="butter8")
    cal = tmp_path / "c.cal.json"
    assert main(["calibrate", str(path), "--points", "0", "1", "--out", str(cal)]) == 0
    replay(qtbot, view, path)
    assert view.estimator_box.findText(LABEL + CALIBRATED) < 0
    view.set_calibration(cal)  # the session shown is replayed again, calibrated
    qtbot.waitUntil(lambda: not view.is_busy(), timeout=120_000)
    choices = [view.estimator_box.itemText(k) for k in range(view.estimator_box.count())]
    listed = [view.cdf_runs.item(k).text() for k in range(view.cdf_runs.count())]
    assert LABEL + CALIBRATED in choices and LABEL + CALIBRATED in listed
    assert LABEL + CALIBRATED in view.cdf_shown()  # the recommended one, calibrated
    assert view.calibration.excluded.text().startswith("points 1, 2 made the calibration")
    assert view.calibration.label.text() == "calibration c.cal.json"
    result = view.replays["c"]
    assert not set(result.points["point"]) & {0, 1}
    assert not set(result.frame["point"]) & {0, 1}
    assert view.stats("c").loc[LABEL + CALIBRATED, "n"] == 4 * 2
    rows = table_rows(view.table)
    assert rows[LABEL + CALIBRATED][-1] == "4"
    view.estimator_box.setCurrentText(LABEL + CALIBRATED)
    np.testing.assert_allclose(view.heatmap.plot.args[0],
                               point_errors(result.frame, result.labels)[LABEL + CALIBRATED])
    view.drill_down(0)
    assert "point 1 made the calibration and is left out" in view.drill_label.text()
    # the headless fusion with the same calibration gives the tab's numbers
    session = Session.load(path, windows=False)
    runs = replay_runs(None)
    correction = calibration.load(cal).correction
    frame = estimates(session, runs, correction=correction)
    frame = frame[~frame["point"].isin([0, 1])]
    headless = point_estimates(session, frame, runs, correction=correction)
    np.testing.assert_allclose(result.points[LABEL + CALIBRATED], headless[LABEL + CALIBRATED])

    view.set_calibration(None)  # cleared: the plain replay again
    qtbot.waitUntil(lambda: not view.is_busy(), timeout=120_000)
    assert view.estimator_box.findText(LABEL + CALIBRATED) < 0
    assert view.calibration.excluded.text() == "" and set(view.replays["c"].points["point"]) \
        == set(range(6))


def test_bad_calibration_files_are_one_sentence_in_the_tab(qtbot, view, small_setup,
                                                           tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    view.set_calibration(bad)
    assert not view.error.isHidden() and "cannot be read" in view.error.text()
    assert view.calibration.calibration is None and view.calibration.label.text() == \
        "no calibration"
    # a calibration of other hardware (another receiver) refuses the session, naming the field
    other = record(small_setup, tmp_path, "o", receiver="butter8")
    cal = tmp_path / "o.cal.json"
    assert main(["calibrate", str(other), "--out", str(cal)]) == 0
    view.set_calibration(cal)
    assert view.error.isHidden()
    replay(qtbot, view, record(small_setup, tmp_path, "m"))
    message = view.error.text()
    assert not view.error.isHidden() and "m" not in view.replays
    assert message.startswith("mock.receiver = 'model' is not allowed with this calibration")
    assert message.count(". ") == 0 and "Traceback" not in message


def test_the_export_writes_the_per_point_tables_and_fused_heatmaps(qtbot, view, small_setup,
                                                                  tmp_path):
    replay(qtbot, view, record(small_setup, tmp_path, "e"))
    view.export_in_background(tmp_path / "out")
    qtbot.waitUntil(lambda: not view.is_busy(), timeout=300_000)
    names = {p.name for p in (tmp_path / "out").iterdir()}
    assert {"e_points.csv", "e_point_statistics.csv", "e_heatmap_fused_adaptive.png"} <= names
    import pandas as pd

    written = pd.read_csv(tmp_path / "out" / "e_points.csv")
    np.testing.assert_allclose(written[LABEL], view.replays["e"].points[LABEL])


def test_a_fused_curve_keeps_its_runs_colour_dash_dotted():
    from labapp.gui import plots

    errors = {"b": np.array([1e-3, 2e-3]), "a" + FUSED: np.array([1e-3, 3e-3])}
    fig = plots.cdf_figure(errors, "t", "log", ["a", "b"])
    b, fused = fig.axes[0].lines
    assert fused.get_color() != b.get_color() and fused.get_linestyle() == "-."
    alone = plots.cdf_figure({"a": errors["a" + FUSED]}, "t", "log", ["a", "b"])
    assert alone.axes[0].lines[0].get_color() == fused.get_color()


EXTRA_SPEAKERS = [(0.5, 0.5, 1.5), (5.5, 0.6, 1.2)]


def test_the_heatmap_shows_the_speaker_picked(qtbot, view, small_setup, tmp_path):
    extra = "".join(f"[[extra_speakers]]\nposition_m = {list(p)}\n" for p in EXTRA_SPEAKERS)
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
    # the drill-down follows: the picked speaker's windows and its own true distance
    view.drill_down(4)
    for k in range(3):
        view.speaker_box.setCurrentIndex(k)
        mine = frame[(frame["point"] == 4) & (frame["speaker"] == k)]
        text = view.drill_label.text()
        assert f"{len(mine)} window(s) heard from S{k + 1}, true distance " \
               f"{mine['true_distance_m'].iloc[0]:.3f} m" in text
        assert f"S{k + 1}: {label} fused" in text and text.count(" fused (") == 1
        assert view._drill_truth.value() == pytest.approx(mine["true_distance_m"].iloc[0])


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
