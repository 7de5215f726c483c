"""The test suite leaves the user's home alone.

tests/conftest.py moves HOME and the XDG folders to a temporary folder before anything is
imported or created; here a GUI test that saves the GUI's settings runs in a fresh pytest with
HOME set to an empty folder, which must still be empty afterwards.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PER_USER = ("HOME", "XDG_CONFIG_HOME", "XDG_DATA_HOME", "XDG_CACHE_HOME", "XDG_STATE_HOME",
            "MPLCONFIGDIR")
SAVES_SETTINGS = "test_the_setup_is_remembered"  # tests/test_gui.py: validate() saves the set-up


def test_a_gui_test_that_saves_settings_writes_nothing_under_home(tmp_path):
    pytest.importorskip("PySide6")
    pytest.importorskip("pytestqt")
    home = tmp_path / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in PER_USER}  # as a user's shell has it
    env["HOME"] = str(home)
    env.setdefault("QT_QPA_PLATFORM", "offscreen")
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "tests/test_gui.py", "-k", SAVES_SETTINGS,
         "-p", "no:cacheprovider", "-q"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "1 passed" in result.stdout
    written = sorted(str(p.relative_to(home)) for p in home.rglob("*"))
    assert written == [], f"a test run wrote under HOME: {written}"


def test_this_session_runs_in_a_temporary_home():
    home = Path(os.environ["HOME"])
    assert home.name.startswith("labapp-test-home-") and Path.home() == home
    for var in PER_USER[1:]:
        assert Path(os.environ[var]).is_relative_to(home), var
    from labapp.userdirs import log_path, settings_path

    assert settings_path().is_relative_to(home) and log_path().is_relative_to(home)
