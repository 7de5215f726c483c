"""Set-up: every field of a session set-up, validated as it is typed.

The form holds the same sections as a set-up TOML. Each edit rebuilds the set-up through
labapp.setup (the one validator): a bad value marks its field with the one-sentence message
and keeps Start disabled. The coverage, the sound speed, a timing diagram and a top view of
room, speaker and grid follow every valid edit.
"""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pyqtgraph as pg
import tomli_w
from PySide6.QtCore import QSettings, Signal
from PySide6.QtWidgets import (
    QComboBox,
    QFileDialog,
    QFormLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QPushButton,
    QScrollArea,
    QVBoxLayout,
    QWidget,
)

from labapp.errors import UserError
from labapp.geometry import true_distances
from labapp.schema import choices, default
from labapp.setup import SessionSetup, SetupFile, setup_from_dict
from labapp.waveforms import coverage


def _settings() -> QSettings:
    """labapp.gui.app.settings(): the one place that says where the GUI's settings live."""
    from labapp.gui.app import settings  # app imports this module, so look it up on use

    return settings()


GROUPS = [
    ("Device", ["device.kind", "device.name", "device.rx_name", "device.trigger",
                "device.ai_range_v", "device.pfi", "device.loopback_channel"]),
    ("Signal", ["ranging.chirp.f_start_hz", "ranging.chirp.f_stop_hz",
                "ranging.chirp.duration_s", "ranging.chirp.amplitude_v",
                "ranging.chirp.offset_v", "ranging.timing.tau_rx_s",
                "ranging.timing.wake_delay_s", "ranging.acquisition.ai_rate_hz",
                "ranging.acquisition.ao_rate_hz", "ranging.acquisition.front_end_band_hz"]),
    ("Room and geometry", ["room.size_m", "room.absorption", "speaker.position_m",
                           "speaker.aim", "speaker.directivity", "grid.x_m", "grid.y_m",
                           "grid.z_m", "grid.order", "session.repetitions"]),
    ("Environment", ["ranging.environment.temperature_c",
                     "ranging.environment.relative_humidity_pct",
                     "ranging.environment.sound_speed_mps"]),
    ("Mock room", ["mock.mode", "mock.noise_v", "mock.latency_s", "mock.seed"]),
]
SETTINGS_KEY = "setup/last_toml"


def _get(data: dict[str, Any], path: str) -> Any:
    for part in path.split("."):
        if not isinstance(data, dict) or part not in data:
            return None
        data = data[part]
    return data


def _put(data: dict[str, Any], path: str, value: Any) -> None:
    *parents, last = path.split(".")
    for part in parents:
        data = data.setdefault(part, {})
    data[last] = value


def _parse(text: str) -> Any:
    """A field's text as a TOML value (number, list, quoted string), else the plain string."""
    text = text.strip()
    if not text:
        return None
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _show(value: Any) -> str:
    """A value as the operator types it: 45000.0, [3.05, 2.2, 1.0], MockDev1."""
    if value is None:
        return ""
    if isinstance(value, str):
        return value
    if isinstance(value, list):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    return tomli_w.dumps({"v": value}).split("=", 1)[1].strip()


class SetupView(QWidget):
    """Emits changed(setup or None) whenever the form becomes valid or invalid."""

    changed = Signal(object)

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.fields: dict[str, QLineEdit | QComboBox] = {}
        self.base: dict[str, Any] = {}
        self.setup: SessionSetup | None = None
        self.error = QLabel()
        self.error.setWordWrap(True)
        self.error.setStyleSheet("color: #b00020; font-weight: bold")
        self.summary = QLabel()
        self.summary.setWordWrap(True)

        form_box = QWidget()
        form_layout = QVBoxLayout(form_box)
        for title, paths in GROUPS:
            group = QGroupBox(title)
            form = QFormLayout(group)
            for path in paths:
                widget = self._field(path)
                form.addRow(path.split(".")[-1], widget)
            form_layout.addWidget(group)
        form_layout.addStretch(1)
        scroll = QScrollArea()
        scroll.setWidget(form_box)
        scroll.setWidgetResizable(True)
        scroll.setMinimumWidth(430)

        self.timing_plot = pg.PlotWidget(title="Timing: chirp frequency, wake-up, window")
        self.timing_plot.setLabel("bottom", "time after T0", units="s")
        self.timing_plot.setLabel("left", "frequency", units="Hz")
        self.map_plot = pg.PlotWidget(title="Top view: room, speaker, grid")
        self.map_plot.setAspectLocked(True)
        self.map_plot.setLabel("bottom", "x", units="m")
        self.map_plot.setLabel("left", "y", units="m")
        # persistent items updated with setData: PlotItem.clear() crashes under PySide6 6.12
        self._chirp_curve = self.timing_plot.plot(pen=pg.mkPen("#1f77b4", width=2))
        self._wake_line = pg.InfiniteLine(0.0, pen=pg.mkPen("#d62728", width=2))
        self._window = pg.LinearRegionItem([0.0, 0.0], movable=False, brush=(44, 160, 44, 80))
        self.timing_plot.addItem(self._wake_line)
        self.timing_plot.addItem(self._window)
        self._room = self.map_plot.plot(pen=pg.mkPen("w", width=2))
        self._points = self.map_plot.plot(pen=None, symbol="o", symbolSize=7,
                                          symbolBrush="#1f77b4")
        self._speaker = self.map_plot.plot(pen=None, symbol="star", symbolSize=16,
                                           symbolBrush="#d62728")

        load, save = QPushButton("Load set-up..."), QPushButton("Save set-up...")
        load.clicked.connect(self._load_dialog)
        save.clicked.connect(self._save_dialog)
        buttons = QHBoxLayout()
        buttons.addWidget(load)
        buttons.addWidget(save)
        buttons.addStretch(1)

        right = QVBoxLayout()
        right.addWidget(self.summary)
        right.addWidget(self.error)
        right.addWidget(self.timing_plot, 1)
        right.addWidget(self.map_plot, 2)
        right.addLayout(buttons)
        layout = QHBoxLayout(self)
        layout.addWidget(scroll)
        layout.addLayout(right, 1)

    def _field(self, path: str) -> QLineEdit | QComboBox:
        options = choices(SetupFile, path)  # a drop-down for every field the schema limits
        if options is not None:
            box = QComboBox()
            box.addItems(options)
            box.currentTextChanged.connect(self.validate)
            widget: QLineEdit | QComboBox = box
        else:
            line = QLineEdit()
            line.textEdited.connect(self.validate)
            widget = line
        widget.setObjectName(path)
        self.fields[path] = widget
        return widget

    # --- data in and out ----------------------------------------------------------------

    def load_dict(self, data: dict[str, Any]) -> None:
        """Fill the form from a set-up dict (TOML layout); unshown keys are kept as they are."""
        self.base = data
        for path, widget in self.fields.items():
            value = _get(data, path)
            if isinstance(widget, QComboBox):
                widget.blockSignals(True)
                widget.setCurrentText(str(value if value is not None
                                          else default(SetupFile, path)))
                widget.blockSignals(False)
            else:
                widget.setText(_show(value))
        self.validate()

    def load_file(self, path: Path) -> None:
        self.load_dict(tomllib.loads(Path(path).read_text()))

    def form_dict(self) -> dict[str, Any]:
        data = copy.deepcopy(self.base)
        grid = data.setdefault("grid", {})
        x_m = self.fields["grid.x_m"]
        if "x_m" in grid or (isinstance(x_m, QLineEdit) and x_m.text().strip()):
            for key in ("points", "csv", "origin_m", "pitch_m", "columns", "rows"):
                grid.pop(key, None)
        for path, widget in self.fields.items():
            text = widget.currentText() if isinstance(widget, QComboBox) else widget.text()
            value = _parse(text)
            if value is None:
                *parents, last = path.split(".")
                parent = _get(data, ".".join(parents))
                if isinstance(parent, dict):
                    parent.pop(last, None)
            else:
                _put(data, path, value)
        return data

    def toml_text(self) -> str:
        return tomli_w.dumps(self.form_dict())

    # --- validation --------------------------------------------------------------------

    def validate(self) -> SessionSetup | None:
        for widget in self.fields.values():
            widget.setStyleSheet("")
            widget.setToolTip("")
        try:
            setup = setup_from_dict(self.form_dict())
        except UserError as exc:
            self.setup = None
            message = str(exc)
            self.error.setText(message)
            for path in self._fields_of(exc):
                self.fields[path].setStyleSheet("background: #ffd6d6")
                self.fields[path].setToolTip(message)
            self.summary.setText("")
            self.changed.emit(None)
            return None
        self.setup = setup
        self.error.setText("")
        self._describe(setup)
        _settings().setValue(SETTINGS_KEY, self.toml_text())
        self.changed.emit(setup)
        return setup

    def _fields_of(self, exc: UserError) -> list[str]:
        """The form fields an error is about, from its `field` (a dotted TOML path; a
        grid point's coverage names the grid, a list item its list)."""
        path = getattr(exc, "field", None) or ""
        path = path.split("[", 1)[0]
        if path in self.fields:
            return [path]
        if path.startswith("grid."):
            return ["grid.x_m", "grid.y_m", "grid.z_m"]
        return [p for p in self.fields if p.startswith(path + ".")] if path else []

    def _describe(self, setup: SessionSetup) -> None:
        r = setup.ranging
        c = r.sound_speed_mps
        cov = coverage(r.chirp.duration_s, r.timing.tau_rx_s, r.wake_delay_s, c)
        d = true_distances(setup.grid, setup.speaker)
        self.summary.setText(
            f"Sound speed {c:.1f} m/s. Coverage {cov.min_m:.2f} .. {cov.max_m:.2f} m "
            f"(wake-up at {1e3 * r.wake_delay_s:.2f} ms, {r.window_samples}-sample window). "
            f"{len(setup.grid.points)} points x {setup.repetitions} = "
            f"{len(setup.grid.points) * setup.repetitions} captures, "
            f"{d.min():.2f} .. {d.max():.2f} m from the speaker.")
        self._draw_timing(setup)
        self._draw_map(setup)

    def _draw_timing(self, setup: SessionSetup) -> None:
        """Chirp frequency over time, the wake-up instant (red) and the window (green)."""
        r = setup.ranging
        t = np.linspace(0, r.chirp.duration_s, 50)
        f = r.chirp.f_start_hz + (r.chirp.f_stop_hz - r.chirp.f_start_hz) * t / r.chirp.duration_s
        self._chirp_curve.setData(t, f)
        self._wake_line.setValue(r.wake_delay_s)
        self._window.setRegion([r.wake_delay_s, r.wake_delay_s + r.timing.tau_rx_s])

    def _draw_map(self, setup: SessionSetup) -> None:
        lx, ly, _ = setup.room.size_m
        self._room.setData([0, lx, lx, 0, 0], [0, 0, ly, ly, 0])
        xyz = setup.grid.xyz()
        self._points.setData(xyz[:, 0], xyz[:, 1])
        sx, sy, _ = setup.speaker.position_m
        self._speaker.setData([sx], [sy])

    # --- files -------------------------------------------------------------------------

    def _load_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Load set-up", "", "Set-up (*.toml)")
        if path:
            self.load_file(Path(path))

    def _save_dialog(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save set-up", "setup.toml",
                                              "Set-up (*.toml)")
        if path:
            Path(path).write_text(self.toml_text())

    def restore_last(self, default: Path) -> None:
        """The last valid set-up of a previous run, else the default TOML."""
        text = _settings().value(SETTINGS_KEY)
        if isinstance(text, str) and text:
            try:
                self.load_dict(tomllib.loads(text))
                if self.setup is not None:
                    return
            except tomllib.TOMLDecodeError:
                pass
        self.load_file(default)
