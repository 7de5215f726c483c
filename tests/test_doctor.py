"""`labapp doctor`: what this computer can do."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from nidaqmx_fake import FakeNidaqmx

from labapp import doctor
from labapp.cli import main

FAKE_LDD = """\
\tlinux-vdso.so.1 (0x00007ffd4b5f2000)
\tlibQt6XcbQpa.so.6 => /site-packages/PySide6/Qt/lib/libQt6XcbQpa.so.6 (0x00007f2c1c000000)
\tlibxcb-cursor.so.0 => not found
\tlibxkbcommon-x11.so.0 => /lib/x86_64-linux-gnu/libxkbcommon-x11.so.0 (0x00007f2c1bf00000)
\tlibxcb-icccm.so.4 => not found
\tlibEGL.so.1 => not found
\tlibxcb-cursor.so.0 => not found
\tlibc.so.6 => /lib/x86_64-linux-gnu/libc.so.6 (0x00007f2c1b800000)
"""
QT_ABORT = (
    "qt.qpa.plugin: From 6.5.0, xcb-cursor0 or libxcb-cursor0 is needed to load the Qt xcb "
    "platform plugin.\n"
    'qt.qpa.plugin: Could not load the Qt platform plugin "xcb" in "" even though it was '
    "found.\n"
    "This application failed to start because no Qt platform plugin could be initialized.\n")


class FakeRun:
    """subprocess.run for check_qt: ldd prints FAKE_LDD, the Qt probe aborts (or works)."""

    def __init__(self, probe_rc=-6, probe_out="", probe_err=QT_ABORT):
        self.calls = []
        self.probe = (probe_rc, probe_out, probe_err)

    def __call__(self, argv, **kwargs):
        self.calls.append(argv)
        if argv[0] == "ldd":
            return subprocess.CompletedProcess(argv, 0, FAKE_LDD, "")
        rc, out, err = self.probe
        return subprocess.CompletedProcess(argv, rc, out, err)

    @property
    def probed(self):
        return any(argv[0] == sys.executable for argv in self.calls)


@pytest.fixture
def fake_xcb_plugin(tmp_path, monkeypatch):
    """A PySide6 plugins folder holding an xcb plugin, and an ldd on the PATH."""
    (tmp_path / "platforms").mkdir()
    for name in ("xcb", "wayland", "offscreen"):
        (tmp_path / "platforms" / f"libq{name}.so").touch()
    monkeypatch.setattr(doctor, "qt_plugin_dir", lambda: tmp_path)
    monkeypatch.setattr(doctor.shutil, "which", lambda name: f"/usr/bin/{name}")


def test_doctor_runs_and_exits_0_here(capsys):
    assert main(["doctor"]) == 0
    lines = capsys.readouterr().out.splitlines()
    heads = ("Python 3.", "Packages: labapp ", "NI-DAQmx: ", "Qt (", "GUI settings: ",
             "Log (tracebacks; send it with a report): ", "New GUI sessions in ",
             "Mock session: ready")
    for head in heads:
        assert any(line.startswith(head) for line in lines), head
    assert len(lines) <= 10  # a few lines


def test_json_has_every_section_and_the_settings_path(capsys):
    assert doctor.main(["--json"]) == 0  # python -m labapp.doctor, the stand-alone entry
    info = json.loads(capsys.readouterr().out)
    assert set(info) == {"python", "packages", "nidaqmx", "qt", "paths", "mock", "ok"}
    assert info["ok"] is True and info["mock"]["ready"] is True
    assert list(info["packages"]) == list(doctor.PACKAGES)
    assert info["packages"]["numpy"] and info["packages"]["labapp"]
    assert {"runtime", "devices", "message"} <= set(info["nidaqmx"])
    assert {"platform", "display", "window", "message", "xcb_missing"} <= set(info["qt"])
    from labapp.userdirs import log_path, settings_path

    assert info["paths"]["settings"] == str(settings_path())
    assert info["paths"]["log"] == str(log_path())
    assert Path(info["paths"]["log"]).parent == Path(info["paths"]["settings"]).parent
    for key in ("settings", "log"):
        assert Path(info["paths"][key]).is_relative_to(os.environ["HOME"])  # conftest's


def test_exit_1_when_the_default_setup_does_not_load(capsys, monkeypatch, tmp_path):
    import labapp.defaults

    monkeypatch.setattr(labapp.defaults, "DEFAULT_CONFIG", tmp_path / "gone.toml")
    assert main(["doctor"]) == 1
    out = capsys.readouterr().out
    assert "Mock session: NOT ready: the default set-up does not load" in out


def test_missing_libraries_are_read_from_ldd_output():
    assert doctor.missing_libraries(FAKE_LDD) == ["libxcb-cursor.so.0", "libxcb-icccm.so.4",
                                                 "libEGL.so.1"]
    assert doctor.missing_libraries("\tlibc.so.6 => /lib/libc.so.6 (0x1)\n") == []
    assert [doctor.debian_package(n) for n in ("libxcb-cursor.so.0", "libxkbcommon-x11.so.0",
                                               "libEGL.so.1", "libdbus-1.so.3")] == [
        "libxcb-cursor0", "libxkbcommon-x11-0", "libegl1", "libdbus-1-3"]


def test_a_failing_xcb_plugin_names_the_missing_libraries(fake_xcb_plugin):
    run = FakeRun()
    qt = doctor.check_qt(env={"DISPLAY": ":0"}, run=run, system="linux")
    assert run.probed and qt["window"] is False
    assert qt["xcb_missing"] == ["libxcb-cursor.so.0", "libxcb-icccm.so.4", "libEGL.so.1"]
    assert qt["apt_packages"] == ["libxcb-cursor0", "libxcb-icccm4", "libegl1"]
    assert "xcb platform plugin cannot load" in qt["message"]
    assert "libxcb-cursor0 is needed" in qt["qt_message"] and "exit code -6" in qt["qt_message"]
    text = "\n".join(doctor.report_lines({**doctor.collect(), "qt": qt}))
    assert "apt-get install libxcb-cursor0 libxcb-icccm4 libegl1" in text


def test_a_working_display_opens_a_window(fake_xcb_plugin):
    run = FakeRun(probe_rc=0, probe_out="xcb\n", probe_err="")
    qt = doctor.check_qt(env={"DISPLAY": ":0"}, run=run, system="linux")
    assert qt["window"] is True and qt["message"] == "Qt opens a window (xcb platform)"


@pytest.mark.parametrize("env", [{}, {"QT_QPA_PLATFORM": "xcb"}, {"QT_QPA_PLATFORM": "wayland"}])
def test_without_a_display_doctor_says_so_and_starts_no_qt(fake_xcb_plugin, env):
    run = FakeRun()
    qt = doctor.check_qt(env=env, run=run, system="linux")
    assert not run.probed
    assert qt["window"] is False and qt["display"] is None
    assert qt["message"].startswith("no display: DISPLAY and WAYLAND_DISPLAY are unset")


def test_an_offscreen_platform_needs_no_display(fake_xcb_plugin):
    run = FakeRun(probe_rc=0, probe_out="offscreen\n", probe_err="")
    qt = doctor.check_qt(env={"QT_QPA_PLATFORM": "offscreen"}, run=run, system="linux")
    assert run.probed and qt["window"] is True and "offscreen platform" in qt["message"]
    assert qt["xcb_missing"] is None  # not the platform in use: not checked


def test_the_real_qt_probe_runs_in_a_child_process():
    qt = doctor.check_qt(env={**os.environ, "QT_QPA_PLATFORM": "offscreen"})
    assert qt["window"] is True, qt["message"]


def test_the_ni_runtime_and_its_devices():
    assert doctor.check_daq(FakeNidaqmx(runtime=False))["runtime"] is False
    found = doctor.check_daq(FakeNidaqmx(devices=(("Dev1", "USB-6212"),)))
    assert found["runtime"] is True
    assert found["devices"] == [{"name": "Dev1", "product": "USB-6212"}]
    assert found["message"] == "devices: Dev1 (USB-6212)"


def test_importing_doctor_loads_nothing_heavy():
    code = ("import sys, labapp.doctor; print([m for m in ('numpy', 'scipy', 'pandas', "
            "'PySide6', 'pyqtgraph', 'nidaqmx') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=Path(__file__).resolve().parent.parent)
    assert out.stdout.strip() == "[]"


def test_the_gui_without_its_extra_is_one_sentence(monkeypatch, capsys):
    """A headless install (no `gui` extra) runs everything but `labapp gui`, which says what
    to install; doctor names the same command."""
    real = doctor.find_spec
    monkeypatch.setattr(doctor, "find_spec",
                        lambda name: None if name in doctor.GUI_NEEDS else real(name))
    assert main(["gui", "--mock"]) == 2
    assert capsys.readouterr().err == (
        "labapp: the GUI needs PySide6 and pyqtgraph, which this installation lacks: "
        "pip install 'labapp[gui]' (in a checkout: pip install -e '.[gui]').\n")
    assert doctor.check_qt()["message"] == (
        "PySide6 is not installed: pip install 'labapp[gui]' (in a checkout: "
        "pip install -e '.[gui]')")
def test_a_platform_qt_lacks_is_named_not_blamed_on_the_display(fake_xcb_plugin):
    run = FakeRun()
    qt = doctor.check_qt(env={"QT_QPA_PLATFORM": "bogus"}, run=run, system="linux")
    assert not run.probed and qt["window"] is False
    assert qt["message"].startswith("QT_QPA_PLATFORM=bogus is not allowed: this Qt has the "
                                    "platforms offscreen, wayland, xcb")
    assert doctor.gui_start_problem({"QT_QPA_PLATFORM": "bogus"}, run, "linux") == qt["message"]
    assert doctor.unknown_platform({"QT_QPA_PLATFORM": "bogus;xcb"}, doctor.qt_plugin_dir()) is None


def test_the_gui_start_is_probed_in_a_child_before_qt_can_abort_it(fake_xcb_plugin):
    """A display that is set but cannot be opened: the probe's failure is the sentence (with
    the missing libraries, when ldd names some), and no Qt starts in this process."""
    aborted = FakeRun(probe_err="qt.qpa.xcb: could not connect to display :99\n"
                                "This application failed to start because no Qt platform "
                                "plugin could be initialized. Reinstalling the application "
                                "may fix this problem.\n")
    reason = doctor.gui_start_problem({"DISPLAY": ":99"}, aborted, "linux")
    assert aborted.probed and "libxcb-cursor.so.0, libxcb-icccm.so.4, libEGL.so.1 missing" in (
        reason)
    doctor.shutil.which = lambda name: None  # no ldd: the display is named
    reason = doctor.gui_start_problem({"DISPLAY": ":99"}, aborted, "linux")
    assert reason.startswith("Qt cannot start on display :99 (qt.qpa.xcb: could not connect "
                             "to display :99 (exit code -6))")
    assert "Reinstall" not in reason
    assert doctor.gui_start_problem({"DISPLAY": ":0"}, FakeRun(0, "xcb\n", ""), "linux") is None


def test_labapp_gui_on_a_display_that_is_not_there_is_one_sentence(tmp_path):
    """A real process: exit 2 and one sentence, not Qt's abort (exit 134 and a core file)."""
    env = {k: v for k, v in os.environ.items() if k not in ("QT_QPA_PLATFORM",
                                                            "WAYLAND_DISPLAY")}
    env.update(DISPLAY=":99", PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    out = subprocess.run([sys.executable, "-m", "labapp.cli", "gui", "--mock"], env=env,
                         cwd=tmp_path, capture_output=True, text=True, timeout=120)
    err = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(err) == 1, out.stderr
    assert err[0].startswith("labapp: the GUI cannot start: ") and "Traceback" not in err[0]
    assert list(tmp_path.iterdir()) == []  # no core file
