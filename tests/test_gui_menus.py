"""The window's menus do what the command line does: import, export, make a calibration,
and open the documentation."""

from pathlib import Path

import pytest

pytest.importorskip("PySide6")

from PySide6.QtGui import QDesktopServices

from labapp.cli import main
from labapp.defaults import source_checkout
from labapp.gui import menus, theme
from labapp.gui.app import MainWindow
from labapp.session.store import SessionStore


@pytest.fixture
def window(qtbot):
    w = MainWindow(mock=True)
    qtbot.addWidget(w)
    return w


@pytest.fixture
def recorded(small_setup, tmp_path):
    out = tmp_path / "rec.labapp"
    assert main(["record", "--mock", "--config", str(small_setup(repetitions=2)), "--out",
                 str(out)]) == 0
    return out


def shown(qtbot, window, path):
    window.analysis.open_session(path)
    qtbot.waitUntil(lambda: window.analysis.shown_path() == path
                    and not window.analysis.is_busy(), timeout=60_000)


def finished(qtbot, window):
    qtbot.waitUntil(lambda: window.menus.task is not None
                    and not window.menus.task.timer.isActive(), timeout=60_000)


def test_export_and_import_are_the_commands(qtbot, window, recorded, tmp_path, capsys):
    shown(qtbot, window, recorded)
    for name, suffix in (("HDF5", ".h5"), ("CSV", ".csv"), ("NPZ bundle", ".npz")):
        out = tmp_path / f"gui{suffix}"
        window.menus.export_session(window.analysis.shown_path(), name, out)
        finished(qtbot, window)
        assert window.said.text() == f"Wrote {out}." and out.stat().st_size > 0
    cli = tmp_path / "cli.csv"
    assert main(["export", str(recorded), "--format", "csv", "--out", str(cli)]) == 0
    assert cli.read_bytes() == (tmp_path / "gui.csv").read_bytes()
    back = tmp_path / "back.labapp"
    window.menus.import_session(tmp_path / "gui.npz", back)
    finished(qtbot, window)
    assert window.said.text() == f"Imported 12 captures into {back}."
    with SessionStore.open(back) as store:
        assert store.count() == 12
    qtbot.waitUntil(lambda: window.analysis.shown_path() == back, timeout=60_000)
    window.menus.import_session(tmp_path / "gui.npz", back)  # the session exists now
    finished(qtbot, window)
    assert "already exists" in window.said.text() and theme.ERROR in window.said.styleSheet()


def test_a_calibration_is_made_and_then_used(qtbot, window, recorded, tmp_path):
    shown(qtbot, window, recorded)
    out = tmp_path / "made.cal.json"
    window.menus.make_calibration(recorded, [0, 1], out)
    finished(qtbot, window)
    assert window.said.text().startswith(f"Wrote the calibration {out}")
    assert window.analysis.calibration.path == out
    qtbot.waitUntil(lambda: not window.analysis.is_busy(), timeout=60_000)
    assert window.analysis.calibration.excluded.text().startswith("points 1, 2 made the "
                                                                  "calibration")
    cli = tmp_path / "cli.cal.json"
    assert main(["calibrate", str(recorded), "--points", "0", "1", "--out", str(cli)]) == 0
    import json
    made, wanted = json.loads(out.read_text()), json.loads(cli.read_text())
    made.pop("created", None), wanted.pop("created", None)
    assert made["samples"] == wanted["samples"]


def test_help_opens_the_docs_and_says_when_they_are_missing(qtbot, window, monkeypatch):
    opened = []
    monkeypatch.setattr(QDesktopServices, "openUrl", lambda url: opened.append(url) or True)
    titles = [a.text() for a in window.menuBar().actions()]
    assert titles == ["&File", "&Help"]
    assert window.menus.open_doc("README.md")
    assert Path(opened[0].toLocalFile()) == source_checkout() / "README.md"
    assert not window.menus.open_doc("docs/none.md")
    assert window.said.text().startswith("docs/none.md is not installed with this copy")
    assert all((source_checkout() / doc).exists() for doc in menus.DOCS.values())
    assert "S: Skip" in menus.KEYS_TEXT and "Ctrl+Tab" in menus.KEYS_TEXT


def test_rt60_writes_the_sweep_and_measures_a_recording_of_it(qtbot, window, tmp_path,
                                                              capsys):
    import json

    import numpy as np
    from scipy.io import wavfile
    from scipy.signal import fftconvolve

    view = window.rt60_view
    sweep_wav = tmp_path / "sweep.wav"
    view.write_sweep(sweep_wav)
    assert view.error.text().startswith(f"Wrote {sweep_wav}: 5 s")
    fs, sweep = wavfile.read(sweep_wav)
    rng = np.random.default_rng(3)
    t = np.arange(int(1.5 * fs)) / fs
    ir = rng.standard_normal(t.size) * np.exp(-6.9078 * t / 0.5)  # T60 0.5 s, every band
    recording = fftconvolve(sweep, ir)[: sweep.size + ir.size]
    wavfile.write(tmp_path / "rec.wav", fs, (recording / np.abs(recording).max()).astype(
        np.float32))
    view.compute_from_wav(tmp_path / "rec.wav", sweep_wav)
    assert "1000 Hz EDT" in view.bands.text() and "T20" in view.bands.text()
    typed = float(view.table.item(2, 1).text())  # the 1000 Hz band's T30
    assert typed == pytest.approx(0.5, rel=0.1)
    curves, title = view.decay.plot.args  # the decay plot: every band's decay curve
    assert sorted(curves) == [250.0, 500.0, 1000.0, 2000.0, 4000.0, 8000.0]
    t, db = curves[1000.0]
    k = np.flatnonzero(db < -30.0)[0]  # a T60 of 0.5 s falls 30 dB in about 0.25 s
    assert t[k] == pytest.approx(0.25, rel=0.15) and title == "Energy decay: rec.wav"
    qtbot.waitUntil(view.decay.is_current, timeout=30_000)
    assert view.decay.axes[0].ylim == (-70.0, 3.0)
    capsys.readouterr()
    assert main(["rt60", str(tmp_path / "rec.wav"), "--sweep", str(sweep_wav), "--json"]) == 0
    cli = {b["band_hz"]: b for b in json.loads(capsys.readouterr().out)["bands"]}
    assert f"{cli[1000.0]['t30_s']:.3f}" == view.table.item(2, 1).text()
    view.write_sweep(sweep_wav)  # it exists now: the command's sentence, in red
    assert view.error.text() == (f"{sweep_wav} already exists: choose another file (nothing is "
                                 "overwritten).")
    assert theme.ERROR in view.error.styleSheet()


def test_a_saved_set_up_keeps_the_comments_of_its_file(qtbot, window, tmp_path, monkeypatch):
    import tomllib

    from PySide6.QtWidgets import QFileDialog

    from labapp.defaults import DEFAULT_CONFIG
    from labapp.gui.keep_comments import rewrite
    from labapp.gui.setup_view import EXTRA

    view = window.setup_view
    view.load_file(DEFAULT_CONFIG)
    original = DEFAULT_CONFIG.read_text()
    assert view.saved_text() == original  # nothing changed: the very file
    view.set_value("ranging.chirp.f_start_hz", "44000.0")
    view.set_value("ranging.timing.wake_delay_s", "0.028")  # commented out in the file
    view.set_value("device.pfi", "")  # left out now
    view.set_value(EXTRA, "[[0.5, 0.5, 1.5]]")
    out = tmp_path / "saved.toml"
    monkeypatch.setattr(QFileDialog, "getSaveFileName", lambda *a, **k: (str(out), ""))
    view._save_dialog()
    text = out.read_text()
    assert tomllib.loads(text) == view.form_dict()  # the values are the form's
    assert "f_start_hz = 44000.0     # the chirp starts high ..." in text
    assert "wake_delay_s = 0.028   # T_A - T0; left out = the standard scenario" in text
    assert '# pfi = "PFI0"' in text and "[[extra_speakers]]\nposition_m = [0.5, 0.5, 1.5]" in text
    kept = [line for line in original.splitlines() if line.lstrip().startswith("#")]
    assert sum(line in text.splitlines() for line in kept) >= len(kept) - 1  # pfi's is new
    assert rewrite("not = [toml", {"a": {"b": 1}}) == "[a]\nb = 1\n"  # else: plain values


def test_the_replay_options_are_the_command_s(qtbot, window, recorded):
    import numpy as np

    from labapp import replay
    from labapp.session.session import Session

    view = window.analysis
    shown(qtbot, window, recorded)
    view.adc_bits.setText("30")
    view._options_changed()  # what leaving the field does
    assert view.error.text() == ("ADC bits = '30' is not allowed: give a whole number of "
                                 "bits from 1 to 24.") and not view.error.isHidden()
    view.adc_bits.setText("8")
    view.sound_speed.setText("340")
    view.refine.setChecked(True)  # replays again with all three
    view._options_changed()
    qtbot.waitUntil(lambda: not view.is_busy(), timeout=60_000)
    assert view.options_text.text() == "replayed with picks refined, 8-bit ADC, c = 340 m/s"
    headless = replay.replay_session(Session.load(recorded, windows=False), view.runs, None,
                                     8, 340.0, True)
    labels = headless.labels
    want = replay.statistics(headless.frame, labels)
    np.testing.assert_allclose(view.stats("rec")[["p50", "p95"]].to_numpy(),
                               want[["p50", "p95"]].to_numpy())
    plain = replay.statistics(replay.replay_session(Session.load(recorded, windows=False),
                                                    view.runs).frame, labels)
    assert not np.allclose(plain[["p50", "p95"]].to_numpy(), want[["p50", "p95"]].to_numpy())


def test_a_predicted_room_is_compared_beside_the_session(qtbot, window, recorded):
    from labapp import replay
    from labapp.session.session import Session

    view = window.analysis
    shown(qtbot, window, recorded)
    view.predict.setText("0.3")
    view._options_changed()
    qtbot.waitUntil(lambda: not view.is_busy() and "rec" in view.predictions, timeout=120_000)
    sessions = {view.compare.item(r, 0).text() for r in range(view.compare.rowCount())}
    assert sessions == {"rec", "rec (predicted room, alpha 0.3)"}
    want = replay.statistics(replay.predicted_frame(Session.load(recorded, windows=False), 0.3,
                                                    view.runs), view.labels)
    assert view.predictions["rec"]["p50"].to_numpy() == pytest.approx(want["p50"].to_numpy())
    view.predict.setText("1.5")
    view._options_changed()
    assert view.error.text().startswith("Predicted room's absorption = '1.5' is not allowed")
