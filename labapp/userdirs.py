"""labapp's per-user folder: the GUI's settings and the log file live there.

Found without Qt, so that the command line, `labapp doctor` and the GUI name the same folder.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


def user_dir() -> Path:
    """<per-user config folder>/labapp.

    The config folder is the one Qt calls GenericConfigLocation, where QSettings("labapp",
    "labapp") wrote, so a set-up remembered by an earlier version is still found:
    $XDG_CONFIG_HOME (when absolute), else ~/.config, on Linux; %LOCALAPPDATA% on Windows;
    ~/Library/Preferences on macOS. Tests move it by moving HOME and XDG_CONFIG_HOME
    (tests/conftest.py).
    """
    if sys.platform == "win32":
        local = os.environ.get("LOCALAPPDATA")
        base = Path(local) if local else Path.home() / "AppData" / "Local"
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Preferences"
    else:
        xdg = os.environ.get("XDG_CONFIG_HOME", "")
        base = Path(xdg) if os.path.isabs(xdg) else Path.home() / ".config"
    return base / "labapp"


def settings_path() -> Path:
    """The one file the GUI keeps its settings in (the last valid set-up), an INI file."""
    return user_dir() / "labapp.conf"


def log_path() -> Path:
    """The log file (labapp.logfile): what went wrong, with tracebacks, for the operator to
    send."""
    return user_dir() / "labapp.log"
