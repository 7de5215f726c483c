"""A measurement set-up as the operator writes it (TOML) and as a session stores it (JSON).

Sections: [ranging.*] (labapp.config), [room], [speaker], [grid], [session], [device] and
[mock]; sessions/paper-room.toml documents every field. Every value is validated here, with
one sentence naming the field, so a bad file never reaches the hardware.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Literal

from drivers.mock import FAULT_KINDS
from labapp.config import ConfigError, RangingConfig
from labapp.geometry import Grid, Point, Room, Speaker, check_inside, true_distances
from labapp.waveforms import coverage

SECTIONS = ("ranging", "room", "speaker", "grid", "session", "device", "mock")


@dataclass(frozen=True)
class DeviceSetup:
    kind: Literal["mock", "nidaq"] = "mock"
    name: str = "MockDev1"
    rx_name: str | None = None
    trigger: Literal["cable", "counter", "internal"] = "cable"
    ai_range_v: float = 1.0
    pfi: str = "PFI0"
    loopback_channel: str | None = None
    timeout_s: float = 2.0


@dataclass(frozen=True)
class MockSetup:
    """The simulated room and front end the mock DAQ hears (ignored with a real device)."""

    mode: Literal["paper", "physical"] = "physical"
    noise_v: float = 0.002
    latency_s: float = 0.0
    jitter_s: float = 0.0
    seed: int = 0
    realtime: bool = False
    faults: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for k, v in self.faults.items():
            if not k.isdigit() or v not in FAULT_KINDS:
                raise ConfigError(f"mock.faults {k!r} = {v!r} is not allowed: map a capture "
                                  f"number to one of {', '.join(FAULT_KINDS)}.")


@dataclass(frozen=True)
class SessionSetup:
    ranging: RangingConfig
    room: Room
    speaker: Speaker
    grid: Grid
    repetitions: int = 1
    notes: str = ""
    device: DeviceSetup = field(default_factory=DeviceSetup)
    mock: MockSetup = field(default_factory=MockSetup)

    def __post_init__(self) -> None:
        if not (isinstance(self.repetitions, int) and 1 <= self.repetitions <= 10_000):
            raise ConfigError(f"session.repetitions = {self.repetitions!r} is not allowed: "
                              "it must be a whole number from 1 to 10000.")
        check_inside(self.room, self.grid, self.speaker)
        r = self.ranging
        cov = coverage(r.chirp.duration_s, r.timing.tau_rx_s, r.wake_delay_s, r.sound_speed_mps)
        for p, d in zip(self.grid.points, true_distances(self.grid, self.speaker), strict=True):
            if not cov.contains(float(d)):
                raise ConfigError(
                    f"grid point {p.index} at {d:.2f} m from the speaker is not allowed: the "
                    f"wake-up time covers {cov.min_m:.2f} .. {cov.max_m:.2f} m.")

    def to_dict(self) -> dict[str, Any]:
        grid = {"order": self.grid.order,
                "points": [[p.index, p.x, p.y, p.z, p.label] for p in self.grid.points]}
        return {"ranging": self.ranging.to_dict(), "room": asdict(self.room),
                "speaker": asdict(self.speaker), "grid": grid,
                "session": {"repetitions": self.repetitions, "notes": self.notes},
                "device": asdict(self.device), "mock": asdict(self.mock)}


def _table(data: dict[str, Any], name: str) -> dict[str, Any]:
    value = data.get(name, {})
    if not isinstance(value, dict):
        raise ConfigError(f"[{name}] = {value!r} is not allowed: it must be a table.")
    return value


def _build(cls: type, section: str, values: dict[str, Any]) -> Any:
    try:
        return cls(**values)
    except TypeError as exc:
        known = ", ".join(f.name for f in fields(cls))
        raise ConfigError(f"[{section}] has a setting that is not known ({exc}): allowed are "
                          f"{known}.") from None


def grid_from(values: dict[str, Any], base: Path | None) -> Grid:
    order = values.get("order", "serpentine")
    if "points" in values:
        return Grid(tuple(Point(int(i), float(x), float(y), float(z), str(label))
                          for i, x, y, z, label in values["points"]), order)
    if "csv" in values:
        path = Path(values["csv"])
        return Grid.from_csv(path if path.is_absolute() or base is None else base / path, order)
    z = float(values.get("z_m", math.nan))
    if "x_m" in values and "y_m" in values:
        return Grid.from_axes(list(values["x_m"]), list(values["y_m"]), z, order)
    if "origin_m" in values:
        return Grid.rectangle(tuple(values["origin_m"]), float(values["pitch_m"]),
                              int(values["columns"]), int(values["rows"]), z, order)
    raise ConfigError("[grid] is not allowed as given: give x_m and y_m, or origin_m, pitch_m, "
                      "columns and rows, or csv (each with z_m), or points.")


def setup_from_dict(data: dict[str, Any], base: Path | None = None) -> SessionSetup:
    for key in data:
        if key not in SECTIONS:
            raise ConfigError(f"[{key}] is not a known section: allowed are "
                              f"{', '.join(SECTIONS)}.")
    room = _table(data, "room")
    absorption = room.get("absorption", 0.3)
    absorption = tuple(absorption) if isinstance(absorption, list) else (float(absorption),) * 6
    if len(absorption) != 6 or not all(0 <= a < 1 for a in absorption):
        raise ConfigError(f"room.absorption = {room.get('absorption')!r} is not allowed: give "
                          "one value or six (x0, x1, y0, y1, z0, z1), each in [0, 1).")
    size = room.get("size_m")
    if not (isinstance(size, list) and len(size) == 3 and all(float(s) > 0 for s in size)):
        raise ConfigError(f"room.size_m = {size!r} is not allowed: give three positive lengths.")
    speaker = _table(data, "speaker")
    session = _table(data, "session")
    return SessionSetup(
        ranging=RangingConfig.from_dict(_table(data, "ranging")),
        room=Room(tuple(float(s) for s in size), absorption),  # type: ignore[arg-type]
        speaker=_build(Speaker, "speaker", {**speaker,
                                            "position_m": tuple(speaker.get("position_m", ())),
                                            "aim": tuple(speaker.get("aim", (0.0, 0.0, 1.0)))}),
        grid=grid_from(_table(data, "grid"), base),
        repetitions=session.get("repetitions", 1),
        notes=str(session.get("notes", "")),
        device=_build(DeviceSetup, "device", _table(data, "device")),
        mock=_build(MockSetup, "mock", _table(data, "mock")),
    )


def load_setup(path: Path) -> SessionSetup:
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ConfigError(f"config file {path} could not be read: {exc.strerror}.") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}.") from None
    return setup_from_dict(data, Path(path).parent)
