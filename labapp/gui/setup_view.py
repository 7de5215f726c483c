"""Set-up: every field of a session set-up in a parameter tree, validated as it is typed.

The tree is made from the set-up schema (labapp.schema: the configuration dataclasses and
their type hints), not by hand: one group per section, in the TOML's layout; one row per field
with a human label and its unit (from the field name's suffix: _hz, _s, _m, ...), a drop-down
where the schema lists the choices, a check box for true/false, and a tooltip that gives the
TOML key, what the schema allows, the default and the comment of the documented default set-up
(sessions/paper-room.toml). Each edit rebuilds the set-up through labapp.setup (the one
validator): a bad value marks its row with the one-sentence message and keeps Start disabled.
The coverage, the sound speed, a timing diagram and a top view of room, speakers (numbered
in the order they play) and grid follow every valid edit.
"""

from __future__ import annotations

import copy
import dataclasses
import re
import tomllib
import types
from pathlib import Path
from typing import Any, Union, get_args, get_origin

import numpy as np
import pyqtgraph as pg
import tomli_w
from pyqtgraph.parametertree import Parameter, registerParameterType
from pyqtgraph.parametertree.parameterTypes import SimpleParameter, StrParameterItem
from PySide6.QtCore import QSettings, Signal
from PySide6.QtGui import QBrush, QColor
from PySide6.QtWidgets import (
    QFileDialog,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QLineEdit,
    QPushButton,
    QSplitter,
    QVBoxLayout,
    QWidget,
)

from labapp.defaults import DEFAULT_CONFIG
from labapp.errors import UserError
from labapp.geometry import true_distances
from labapp.gui import theme
from labapp.gui.keep_comments import rewrite
from labapp.gui.keys import LeavingParameterTree
from labapp.schema import choices, default, describe, hints
from labapp.setup import SessionSetup, SetupFile, setup_from_dict
from labapp.userdirs import settings_path
from labapp.waveforms import coverage


def _settings() -> QSettings:
    """The GUI's settings, always in labapp.userdirs.settings_path() (INI on every system)."""
    return QSettings(str(settings_path()), QSettings.Format.IniFormat)


SETTINGS_KEY = "setup/last_toml"
SECTION_ORDER = ("device", "ranging", "room", "speaker", "extra_speakers", "grid", "session",
                 "mock")
UNITS = {"hz": "Hz", "s": "s", "m": "m", "v": "V", "c": "°C", "pct": "%", "kpa": "kPa",
         "mps": "m/s", "ah": "Ah", "ppm": "ppm"}
# words of field names as an operator says them (a vocabulary, not per-field text)
WORDS = {"ai": "AI", "ao": "AO", "adc": "ADC", "rx": "RX", "pfi": "PFI", "tau": "τ",
         "csv": "CSV", "min": "minimum", "max": "maximum", "co2": "CO2", "mic": "microphone"}
TIMING_TITLE = "Timing: chirp frequency, wake-up (red), window (green)"
MAP_TITLE = "Top view: room, speakers (stars, numbered in playing order), grid"
SECTION_TITLES = {"ranging": "Signal", "mock": "Mock room (simulated DAQ)",
                  "extra_speakers": "Extra speakers"}
EXTRA = "extra_speakers.position_m"  # one row for the [[extra_speakers]] tables' positions


# --- the schema as a tree ------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Field:
    path: str  # the dotted TOML key, as errors name it
    hint: Any
    default: Any

    @property
    def name(self) -> str:
        return self.path.rsplit(".", 1)[-1]

    @property
    def unit(self) -> str | None:
        return unit_of(self.name)

    @property
    def title(self) -> str:
        return label_of(self.name)

    @property
    def kind(self) -> str:
        """The parameter type: a drop-down (choices), a check box (bool), else typed text."""
        if choices(SetupFile, self.path) is not None:
            return "list"
        return "bool" if self.hint is bool else "str"

    @property
    def takes_text(self) -> bool:
        """A text field (the typed text is the value; no TOML quoting needed)."""
        return all(h in (str, type(None)) for h in _alternatives(self.hint))


@dataclasses.dataclass(frozen=True)
class PositionsField(Field):
    """[[extra_speakers]] as one typed row: their positions, [[x, y, z], ...] in playing
    order after [speaker]; each table's other keys (aim, directivity) stay as in the file."""

    @property
    def title(self) -> str:
        return "Positions (m): S2, S3, ..."

    @property
    def kind(self) -> str:
        return "str"

    @property
    def takes_text(self) -> bool:
        return False


def _alternatives(hint: Any) -> tuple[Any, ...]:
    """The alternatives of a union (X | None gives (X, NoneType)), else (hint,)."""
    return get_args(hint) if get_origin(hint) in (Union, types.UnionType) else (hint,)


def unit_of(name: str) -> str | None:
    """The unit a field's name ends with: f_start_hz -> Hz, temperature_c -> °C."""
    suffix = name.rsplit("_", 1)[-1] if "_" in name else ""
    return UNITS.get(suffix)


def label_of(name: str) -> str:
    """A field name as a label: f_start_hz -> "Start frequency (Hz)"."""
    words = name.split("_")
    unit = unit_of(name)
    if unit is not None:
        words = words[:-1]
    if words[0] == "f" and len(words) > 1:  # f_start: the start frequency
        words = [*words[1:], "frequency"]
    text = " ".join(WORDS.get(w, w) for w in words)
    if text[0].isascii():
        text = text[0].upper() + text[1:]
    return f"{text} ({unit})" if unit else text


def in_words(message: str, shown: dict[str, str]) -> str:
    """A message with each key of `shown` it names (a whole key, the longest first)
    replaced by what the screen calls it."""
    for key in sorted(shown, key=len, reverse=True):
        if key in message:
            message = re.sub(rf"(?<![\w.]){re.escape(key)}(?!\w)", shown[key], message)
    return message


def breadcrumb(path: str) -> str:
    """A field's place in the tree: 'Signal > Acquisition > AI rate (Hz)'."""
    parts = path.split(".")
    sections = [section_title(".".join(parts[:k + 1])) for k in range(len(parts) - 1)]
    return " > ".join([*sections, label_of(parts[-1])])


def section_title(path: str) -> str:
    last = path.rsplit(".", 1)[-1]
    return SECTION_TITLES.get(path, last[0].upper() + last[1:])


def schema_tree(cls: type = SetupFile, prefix: str = "") -> list[tuple[str, list[Any]]]:
    """[(section path, [Field or (subsection path, [...])])] from the dataclasses' fields.
    Tables of free keys (mock.faults), explicit point lists and arrays of tables stay in the
    file as they are."""
    items: list[Any] = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        hint = hints(cls)[f.name]
        path = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(hint):
            items.append((path, schema_tree(hint, path + ".")))  # type: ignore[arg-type]
        elif get_origin(hint) is dict or _nested_list(hint):
            continue
        else:
            items.append(Field(path, hint, None if f.default is dataclasses.MISSING
                               else f.default))
    return items


def _nested_list(hint: Any) -> bool:
    """A list of lists or of tables (grid.points, [[extra_speakers]]): no one-line value."""
    for alternative in _alternatives(hint):
        if get_origin(alternative) is tuple and any(
                get_origin(a) is tuple or dataclasses.is_dataclass(a)
                for a in get_args(alternative)):
            return True
    return False


def _section_rank(item: Any) -> int:
    """The TOML's order of sections; a section it does not list goes last."""
    name = item[0] if isinstance(item, tuple) else item.path.split(".")[0]
    return SECTION_ORDER.index(name) if name in SECTION_ORDER else len(SECTION_ORDER)


def documented(text: str) -> dict[str, str]:
    """The comment of each key in a documented set-up TOML: on its line, on the indented
    comment lines after it, or on the comment lines just above it; commented-out keys too."""
    notes: dict[str, list[str]] = {}
    section, last, above = "", None, []  # type: tuple[str, str | None, list[str]]
    key_line = re.compile(r"^(#\s*)?([A-Za-z_][\w]*)\s*=\s*[^#]*?(?:#\s?(.*))?$")
    for raw in text.splitlines():
        line = raw.rstrip()
        header = re.match(r"^\[([\w.]+)\]", line)
        if header:
            section, last, above = header.group(1), None, []
            continue
        if re.match(r"^\s+#", line) and last is not None:  # an indented continuation
            notes[last].append(line.strip().lstrip("#").strip())
            continue
        match = key_line.match(line)
        if match and match.group(1) and line.lstrip("# ").split("#")[0].count("=") > 1:
            match = None  # "# a = 1, b = 2": prose naming several keys, not one left out
        if match and section:
            last = f"{section}.{match.group(2)}"
            notes[last] = [*above, *([match.group(3).strip()] if match.group(3) else [])]
            above = []
            continue
        if line.startswith("#"):
            above.append(line.lstrip("#").strip())
        else:
            above, last = [], None if not line else last
    return {k: re.sub(r"\s+", " ", " ".join(v)).strip() for k, v in notes.items() if v}


def captures_text(setup: SessionSetup) -> str:
    """'63 points x 3 repetitions x 3 speakers = 567 captures' (no speakers with one)."""
    n, reps, speakers = len(setup.grid.points), setup.repetitions, len(setup.played)
    text = f"{n} points x {reps} repetition{'s' if reps > 1 else ''}"
    if speakers > 1:
        text += f" x {speakers} speakers"
    return f"{text} = {n * reps * speakers} captures"


# --- values in and out -----------------------------------------------------------------------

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
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    return tomli_w.dumps({"v": value}).split("=", 1)[1].strip()


def draw_speakers(plot: pg.PlotWidget, stars: pg.PlotDataItem, labels: list[pg.TextItem],
                  setup: SessionSetup) -> list[pg.TextItem]:
    """Every speaker of the set-up as a star, numbered S1, S2, ... in playing order, on a
    top view; returns the new labels (the old ones are removed)."""
    xy = np.array([s.position_m[:2] for s in setup.played])
    stars.setData(xy[:, 0], xy[:, 1])
    for label in labels:
        plot.removeItem(label)
    labels = [pg.TextItem(f"S{k + 1}", color=theme.TEXT, anchor=(-0.2, 1.0))
              for k in range(len(xy))]
    for label, (x, y) in zip(labels, xy, strict=True):
        label.setPos(x, y)
        plot.addItem(label)
    return labels


class TypedItem(StrParameterItem):
    """A row of typed text that, left empty, reads as what that means (its default, or
    "not set"), greyed, whether it is being edited or not."""

    def makeWidget(self) -> QLineEdit:
        widget = super().makeWidget()
        widget.setPlaceholderText(self.param.opts.get("placeholder", ""))
        return widget

    def updateDisplayLabel(self, value: Any = None) -> None:
        value = self.param.value() if value is None else value
        empty = not str(value).strip()
        self.displayLabel.setText(self.param.opts.get("placeholder", "") if empty
                                  else str(value))
        self.displayLabel.setStyleSheet(f"color: {theme.MUTED}; font-style: italic" if empty
                                        else "")


class TypedParameter(SimpleParameter):
    itemClass = TypedItem


registerParameterType("typed", TypedParameter, override=True)


class SetupView(QWidget):
    """Emits changed(setup or None) whenever the form becomes valid or invalid."""

    changed = Signal(object)

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.fields: dict[str, Field] = {}
        self.params: dict[str, Parameter] = {}
        self._texts: dict[str, Any] = {}  # what each row holds now, as typed
        self._marked: list[str] = []
        self._loading = False
        self.base: dict[str, Any] = {}
        self.setup: SessionSetup | None = None
        self.notes = documented(Path(DEFAULT_CONFIG).read_text())
        self.notes.setdefault(EXTRA, "[[x, y, z], ...]: the speakers played after [speaker], "
                                     "in turn (the mock only); empty: one speaker.")
        self.error = QLabel()
        self.error.setWordWrap(True)
        self.error.setStyleSheet(f"color: {theme.ERROR}; font-weight: bold")
        self.summary = QLabel()
        self.summary.setWordWrap(True)

        extra = ("extra_speakers", [PositionsField(EXTRA, tuple[tuple[float, float, float], ...],
                                                   None)])
        top = sorted([*schema_tree(), extra], key=_section_rank)
        self.root = Parameter.create(name="setup", type="group",
                                     children=[self._spec(item) for item in top])
        for param in self.params.values():
            param.sigValueChanging.connect(self._typed)
            param.sigValueChanged.connect(self._typed)
        self.tree = LeavingParameterTree(showHeader=True)
        self.tree.setParameters(self.root, showTop=False)
        for path in self.params:  # hovering any part of a row shows what it is
            self._show_tip(path, self._tip(self.fields[path]))
        self.tree.setHeaderLabels(["field", "value"])
        header = self.tree.header()
        header.setSectionResizeMode(0, QHeaderView.ResizeMode.ResizeToContents)
        header.setSectionResizeMode(1, QHeaderView.ResizeMode.Stretch)
        self.tree.setMinimumWidth(560)
        self.tree.setAlternatingRowColors(False)

        self.timing_plot = pg.PlotWidget()
        theme.style_plot(self.timing_plot, TIMING_TITLE, ("time after T0", "s"),
                         ("frequency", "Hz"))
        self.map_plot = pg.PlotWidget()
        theme.style_plot(self.map_plot, MAP_TITLE,
                         ("x", "m"), ("y", "m"))
        self.map_plot.setAspectLocked(True)
        # persistent items updated with setData: PlotItem.clear() crashes under PySide6 6.12
        self._chirp_curve = self.timing_plot.plot(pen=theme.pen(theme.COLOURS[0], 2))
        self._wake_line = pg.InfiniteLine(0.0, pen=theme.pen(theme.CURRENT, 2))
        self._window = pg.LinearRegionItem([0.0, 0.0], movable=False, brush=(44, 160, 44, 80))
        self.timing_plot.addItem(self._wake_line)
        self.timing_plot.addItem(self._window)
        self._room = self.map_plot.plot(pen=theme.pen(theme.ROOM, 2))
        self._points = self.map_plot.plot(pen=None, symbol="o", symbolSize=7,
                                          symbolBrush=theme.POINTS, symbolPen=None)
        self._speaker = self.map_plot.plot(pen=None, symbol="star", symbolSize=18,
                                           symbolBrush=theme.SPEAKER, symbolPen=theme.TEXT)
        self.speaker_labels: list[pg.TextItem] = []  # S1, S2, ... beside each star

        load, save = QPushButton("Load set-up..."), QPushButton("Save set-up...")
        load.clicked.connect(self._load_dialog)
        save.clicked.connect(self._save_dialog)
        buttons = QHBoxLayout()
        buttons.addWidget(load)
        buttons.addWidget(save)
        buttons.addStretch(1)

        right = QWidget()
        rl = QVBoxLayout(right)
        rl.setContentsMargins(0, 0, 0, 0)
        rl.addWidget(self.summary)
        rl.addWidget(self.error)
        rl.addWidget(self.timing_plot, 1)
        rl.addWidget(self.map_plot, 2)
        left = QWidget()
        ll = QVBoxLayout(left)
        ll.setContentsMargins(0, 0, 0, 0)
        ll.addWidget(self.tree, 1)
        ll.addLayout(buttons)
        split = QSplitter()
        split.addWidget(left)
        split.addWidget(right)
        split.setStretchFactor(0, 0)
        split.setStretchFactor(1, 1)
        split.setSizes([600, 800])
        layout = QHBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(split)

    # --- the tree ----------------------------------------------------------------------

    def _spec(self, item: Any) -> dict[str, Any]:
        if isinstance(item, tuple):
            path, children = item
            return {"name": path.rsplit(".", 1)[-1], "title": section_title(path),
                    "type": "group", "children": [self._spec(c) for c in children]}
        f: Field = item
        self.fields[f.path] = f
        spec: dict[str, Any] = {"name": f.name, "title": f.title, "type": f.kind,
                                "tip": self._tip(f), "default": None}  # no reset buttons
        if f.kind == "list":
            spec["limits"] = choices(SetupFile, f.path)
            spec["value"] = str(f.default) if f.default is not None else spec["limits"][0]
        elif f.kind == "bool":
            spec["value"] = bool(f.default)
        else:
            spec.update(type="typed", value="", placeholder=self.placeholder_of(f))
        param = Parameter.create(**spec)
        self.params[f.path] = param
        self._texts[f.path] = spec["value"]
        return param  # type: ignore[return-value]

    def placeholder(self, path: str) -> str:
        return self.placeholder_of(self.fields[path])

    @staticmethod
    def placeholder_of(f: Field) -> str:
        """What an empty typed row means: its default, or that it is left out."""
        return "not set" if f.default is None else f"default {_show(f.default)}"

    def _tip(self, f: Field) -> str:
        shown = "none (left out)" if f.default is None else _show(f.default) or '""'
        parts = [f"{f.path}: {describe(f.hint)}", f"default {shown}"]
        if f.unit:
            parts[0] += f", in {f.unit}"
        note = self.notes.get(f.path)
        return "; ".join(parts) + "." + (f"\n{note}" if note else "")

    def _typed(self, param: Parameter, value: Any) -> None:
        path = self._path_of(param)
        self._texts[path] = value
        if not self._loading:
            self.validate()

    def _path_of(self, param: Parameter) -> str:
        names = []
        p: Parameter | None = param
        while p is not None and p is not self.root:
            names.append(p.name())
            p = p.parent()
        *sections, name = reversed(names)
        return ".".join([*sections, name])

    # --- data in and out ----------------------------------------------------------------

    def set_value(self, path: str, value: Any) -> None:
        """Put a value into a row as the operator would (text for typed rows)."""
        param = self.params[path]
        param.setValue(value if self.fields[path].kind != "str" else str(value))
        self._texts[path] = param.value()
        self.validate()

    def value(self, path: str) -> Any:
        return self._texts[path]

    def marked(self) -> list[str]:
        """The rows marked as holding the error shown."""
        return list(self._marked)

    def load_dict(self, data: dict[str, Any]) -> None:
        """Fill the tree from a set-up dict (TOML layout); unshown keys are kept as they are."""
        self.base = data
        self._loading = True
        try:
            for path, param in self.params.items():
                value = _get(data, path) if path != EXTRA else [
                    table.get("position_m") for table in data.get("extra_speakers", ())]
                kind = self.fields[path].kind
                shown: Any
                if kind == "list":
                    shown = str(value if value is not None else default(SetupFile, path))
                elif kind == "bool":
                    shown = bool(value if value is not None else self.fields[path].default)
                else:
                    shown = _show(value)
                param.setValue(shown)
                self._texts[path] = shown
        finally:
            self._loading = False
        self.validate()

    def load_file(self, path: Path) -> None:
        text = Path(path).read_text()
        self.load_dict(tomllib.loads(text))
        self.template = text  # Save keeps its comments

    template = DEFAULT_CONFIG.read_text()  # the layout and comments a saved set-up keeps

    def saved_text(self) -> str:
        """The set-up as Save set-up... writes it: laid out as the file it was loaded from
        (else the documented default), its comments kept (labapp.gui.keep_comments)."""
        return rewrite(self.template, self.form_dict())

    def form_dict(self) -> dict[str, Any]:
        data = copy.deepcopy(self.base)
        grid = data.setdefault("grid", {})
        x_m = self._texts.get("grid.x_m", "")
        if "x_m" in grid or (isinstance(x_m, str) and x_m.strip()):
            for key in ("points", "csv", "origin_m", "pitch_m", "columns", "rows"):
                grid.pop(key, None)
        for path, f in self.fields.items():
            text = self._texts[path]
            if path == EXTRA:
                self._put_extra(data, _parse(str(text)))
                continue
            if f.kind == "bool":
                value: Any = bool(text)
            elif f.takes_text:
                value = str(text).strip() or None
            else:
                value = _parse(str(text))
            if value is None:
                *parents, last = path.split(".")
                parent = _get(data, ".".join(parents))
                if isinstance(parent, dict):
                    parent.pop(last, None)
            else:
                _put(data, path, value)
        return data

    @staticmethod
    def _put_extra(data: dict[str, Any], positions: Any) -> None:
        """The positions row into [[extra_speakers]] tables, each keeping its other keys;
        anything but a list of positions goes to the validator as typed, for its sentence."""
        if positions is None or positions == []:
            data.pop("extra_speakers", None)
            return
        if not isinstance(positions, list):
            data["extra_speakers"] = positions
            return
        tables = list(data.get("extra_speakers") or [])
        data["extra_speakers"] = [
            {**(tables[k] if k < len(tables) and isinstance(tables[k], dict) else {}),
             "position_m": p} for k, p in enumerate(positions)]

    def toml_text(self) -> str:
        return tomli_w.dumps(self.form_dict())

    # --- validation --------------------------------------------------------------------

    def validate(self) -> SessionSetup | None:
        self._mark([], "")
        try:
            setup = setup_from_dict(self.form_dict()).check_recordable()
        except UserError as exc:
            self.setup = None
            message = self.on_screen(str(exc))
            self.error.setText(message)
            self._mark(self._fields_of(exc), message)
            self.summary.setText("")
            self._plots_current(False)
            self.changed.emit(None)
            return None
        self.setup = setup
        self.error.setText("")
        self._describe(setup)
        self._plots_current(True)
        _settings().setValue(SETTINGS_KEY, self.toml_text())
        self.changed.emit(setup)
        return setup

    def on_screen(self, message: str) -> str:
        """A set-up error in the tree's words: each TOML key it names becomes the row's
        place and label, 'Signal > Acquisition > AI rate (Hz)' for
        ranging.acquisition.ai_rate_hz."""
        message = re.sub(r"(?<![\w.])extra_speakers\[(\d+)\]\.(\w+)",
                         lambda m: f"Extra speakers > {label_of(m[2])} of S{int(m[1]) + 2}",
                         message)
        return in_words(message, {path: breadcrumb(path) for path in self.fields})

    def _mark(self, paths: list[str], message: str) -> None:
        """Rows with the error: red, the message as their tooltip (others as documented)."""
        for path in set(self._marked) | set(paths):
            bad = path in paths
            param = self.params[path]
            self._show_tip(path, message if bad else self._tip(self.fields[path]))
            for item in list(param.items):
                brush = QBrush(QColor(theme.ERROR_FILL)) if bad else QBrush()
                for column in (0, 1):
                    item.setBackground(column, brush)
                widget = getattr(item, "widget", None)
                if widget is not None and self.fields[path].kind == "str":
                    widget.setStyleSheet(f"border: 0px; background: {theme.ERROR_FILL}"
                                         if bad else "border: 0px")
        self._marked = list(paths)

    def _show_tip(self, path: str, tip: str) -> None:
        """The row's tooltip on its label, its shown value and its editor alike."""
        for item in list(self.params[path].items):
            for column in (0, 1):
                item.setToolTip(column, tip)
            for part in ("displayLabel", "widget"):
                widget = getattr(item, part, None)
                if widget is not None:
                    widget.setToolTip(tip)

    def _fields_of(self, exc: UserError) -> list[str]:
        """The rows an error is about, from its `field` (a dotted TOML path; a grid point's
        coverage names the grid, a list item its list)."""
        path = getattr(exc, "field", None) or ""
        path = path.split("[", 1)[0]
        if path in self.fields:
            return [path]
        if path.startswith("grid."):
            return ["grid.x_m", "grid.y_m", "grid.z_m"]
        return [p for p in self.fields if p.startswith(path + ".")] if path else []

    def _plots_current(self, current: bool) -> None:
        """While a field is wrong the plots still show the last valid set-up: they say so
        (typing 120000 passes through a valid 12000 Hz that they would otherwise show)."""
        for plot, title in ((self.timing_plot, TIMING_TITLE), (self.map_plot, MAP_TITLE)):
            if current:
                plot.setTitle(title, color=theme.TEXT, size=f"{theme.TITLE_PT}pt")
            else:
                plot.setTitle(f"{title}: the last valid set-up, not the one above",
                              color=theme.ERROR, size=f"{theme.TITLE_PT}pt")

    def _describe(self, setup: SessionSetup) -> None:
        r = setup.ranging
        c = r.sound_speed_mps
        cov = coverage(r.chirp.duration_s, r.timing.tau_rx_s, r.wake_delay_s, c)
        d = true_distances(setup.grid, setup.speaker)
        self.summary.setText(
            f"Sound speed {c:.1f} m/s. Coverage {cov.min_m:.2f} .. {cov.max_m:.2f} m "
            f"(wake-up at {1e3 * r.wake_delay_s:.2f} ms, {r.window_samples}-sample window). "
            f"{captures_text(setup)}, {d.min():.2f} .. {d.max():.2f} m from the speaker"
            f"{' S1' if len(setup.played) > 1 else ''}.")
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
        self.speaker_labels = draw_speakers(self.map_plot, self._speaker, self.speaker_labels,
                                            setup)

    # --- files -------------------------------------------------------------------------

    def _load_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Load set-up", "", "Set-up (*.toml)")
        if path:
            self.load_file(Path(path))

    def _save_dialog(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save set-up", "setup.toml",
                                              "Set-up (*.toml)")
        if path:
            Path(path).write_text(self.saved_text())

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

