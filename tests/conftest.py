"""Shared fixtures: the paper's configuration and an exact anechoic receiver; and a home of
the test session's own."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

# The user's home is left alone: before anything below is imported, so
# before any QApplication or QSettings exists, every per-user folder points into a temporary
# folder that is removed at the end. The GUI's settings and the log file (labapp.userdirs),
# matplotlib's and fontconfig's caches and Qt's own files land there, also in the processes
# tests start (they inherit the environment). tests/test_home_isolation.py checks it.
PER_USER = {"HOME": "", "XDG_CONFIG_HOME": ".config", "XDG_DATA_HOME": ".local/share",
            "XDG_CACHE_HOME": ".cache", "XDG_STATE_HOME": ".local/state",
            "MPLCONFIGDIR": ".config/matplotlib"}
if os.name == "nt":
    PER_USER["USERPROFILE"] = ""
_USER_ENV = {var: os.environ.get(var) for var in PER_USER}
TEST_HOME = Path(tempfile.mkdtemp(prefix="labapp-test-home-"))
for _var, _sub in PER_USER.items():
    (TEST_HOME / _sub).mkdir(parents=True, exist_ok=True)
    os.environ[_var] = str(TEST_HOME / _sub)
os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")  # GUI tests run without a display

try:
    from PySide6.QtCore import QSettings, QStandardPaths
except ImportError:  # the GUI tests skip themselves
    pass
else:  # Qt's test mode also covers systems whose locations no variable steers
    QStandardPaths.setTestModeEnabled(True)
    _qt_config = QStandardPaths.writableLocation(
        QStandardPaths.StandardLocation.GenericConfigLocation)
    for _format in (QSettings.Format.NativeFormat, QSettings.Format.IniFormat):
        QSettings.setPath(_format, QSettings.Scope.UserScope, _qt_config)

import numpy as np  # noqa: E402  (after the home is moved: imports may write there)
import pytest  # noqa: E402

from labapp.config import RangingConfig  # noqa: E402
from labapp.ranging import PulseCompressor  # noqa: E402


def anechoic_window(comp: PulseCompressor, distance_m: float, gain: float = 1.0) -> np.ndarray:
    """The direct path alone, evaluated exactly at the receiver's sample instants."""
    t = comp.wake_delay_s + np.arange(comp.n_rx) / comp.fs_hz
    return gain * comp.chirp.real(t - distance_m / comp.sound_speed_mps)


@pytest.fixture(scope="session")
def direct_path():
    """anechoic_window as a fixture (a site-packages 'tests' package shadows plain imports)."""
    return anechoic_window


@pytest.fixture(scope="session")
def paper_comp() -> PulseCompressor:
    return PulseCompressor.from_config(RangingConfig.paper())


def pytest_addoption(parser):
    parser.addoption("--daq-device", default=None,
                     help="NI device name (e.g. Dev1) for the hardware tests; skipped without it")


def pytest_configure(config):
    config.addinivalue_line("markers", "hardware: needs a real USB-6212 (--daq-device NAME)")


def pytest_unconfigure(config):
    """The user's own per-user folders back, the session's temporary home removed."""
    for var, value in _USER_ENV.items():
        if value is None:
            os.environ.pop(var, None)
        else:
            os.environ[var] = value
    shutil.rmtree(TEST_HOME, ignore_errors=True)


def pytest_collection_modifyitems(config, items):
    if config.getoption("--daq-device"):
        return
    skip = pytest.mark.skip(reason="no --daq-device given: hardware tests need a USB-6212")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(skip)


SMALL_SETUP = """
[ranging.acquisition]
front_end_band_hz = [25000.0, 45000.0]
[room]
size_m = [6.0, 4.27, 3.41]
absorption = [0.10, 0.10, 0.10, 0.10, 0.05, 0.60]
[speaker]
position_m = [3.05, 2.20, 1.00]
directivity = "quasi-omni"
[grid]
x_m = [2.66, 2.04, 1.42]
y_m = [2.13, 1.52]
z_m = 1.0
[session]
repetitions = {repetitions}
[device]
name = "MockDev1"
[mock]
noise_v = 0.002
realtime = {realtime}
{extra}
"""


@pytest.fixture
def small_setup(tmp_path):
    """Write a 3 x 2 grid set-up TOML; returns a function taking repetitions, realtime, extra."""
    def write(repetitions=2, realtime=False, extra="", name="small.toml"):
        path = tmp_path / name
        path.write_text(SMALL_SETUP.format(repetitions=repetitions,
                                           realtime=str(realtime).lower(), extra=extra))
        return path
    return write


@pytest.fixture(autouse=True)
def no_run_left_behind(request, monkeypatch):
    """A GUI test that fails mid-run must not hang: closing its window would ask "stop the
    running session?" in a modal box nobody answers. Tests of that box patch it themselves."""
    if not request.node.path.name.startswith("test_gui"):
        return
    from PySide6.QtWidgets import QMessageBox

    monkeypatch.setattr(QMessageBox, "question",
                        lambda *args, **kwargs: QMessageBox.StandardButton.Yes)


def one_sentence(capsys) -> str:
    """The one line a refused command printed: 'labapp: ...', no traceback."""
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("labapp: ") and "Traceback" not in err[0], err
    return err[0]


def option_error(capsys, argv) -> str:
    """An option refused while the arguments are parsed: nothing else ran."""
    from labapp.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0].startswith("usage: ") and "Traceback" not in "".join(err)
    return err[-1]
