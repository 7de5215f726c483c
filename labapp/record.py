"""Recording a session: the set-up's driver (mock room or USB-6212), the store, the procedure."""

from __future__ import annotations

import platform
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

import labapp
from drivers.base import BaseDriver
from drivers.mock import FaultPlan, MockUSB6212
from labapp.acoustics import AcousticChannel, ChannelModel, ShoeboxRoom
from labapp.acoustics.microphone import RoomMicrophone
from labapp.acoustics.transducers import (
    BandPass,
    Directivity,
    Omni,
    PistonTweeter,
    QuasiOmni,
)
from labapp.acquisition import chirp_of, measurement_config
from labapp.geometry import true_distances
from labapp.procedure import CaptureDone, Confirm, Event, Failed, GridProcedure, PointStarted
from labapp.ranging.estimators import EstimatorRun, default_runs
from labapp.session.provenance import recorded_with
from labapp.session.store import SessionError, SessionStore
from labapp.setup import SessionSetup, setup_from_dict


def mock_room(setup: SessionSetup) -> RoomMicrophone:
    """The simulated replica of the set-up's room that the mock DAQ hears."""
    r = setup.ranging
    band = r.acquisition.front_end_band_hz
    model = ChannelModel.of(setup.mock.mode)
    if model.mode == "physical":
        model = ChannelModel("physical", False, True, BandPass(*band) if band else None)
    directivities: dict[str, Directivity] = {
        "omni": Omni(), "quasi-omni": QuasiOmni(), "tweeter": PistonTweeter(aim=setup.speaker.aim)}
    directivity = directivities[setup.speaker.directivity]
    channel = AcousticChannel(ShoeboxRoom(setup.room.size_m, setup.room.absorption),
                              np.asarray(setup.speaker.position_m), chirp_of(r), model,
                              r.environment, directivity)
    return RoomMicrophone(channel, r.chirp, noise_v=setup.mock.noise_v, seed=setup.mock.seed)


def build_driver(setup: SessionSetup) -> BaseDriver:
    """The set-up's driver; a kind the schema does not know is refused, never the mock."""
    if setup.device.kind == "nidaq":
        from drivers.nidaq import NidaqDriver

        return NidaqDriver()
    if setup.device.kind != "mock":
        raise SessionError(f"device.kind = {setup.device.kind!r} is not allowed: it must be "
                           "'mock' or 'nidaq'.")
    m = setup.mock
    devices = tuple(filter(None, (setup.device.name, setup.device.rx_name)))
    faults = FaultPlan({int(k): v for k, v in m.faults.items()})  # type: ignore[misc]
    return MockUSB6212(mock_room(setup), devices=devices, latency_s=m.latency_s,
                       jitter_s=m.jitter_s, seed=m.seed, faults=faults, realtime=m.realtime)


def session_meta(setup: SessionSetup) -> dict[str, Any]:
    import scipy

    return {
        "setup": setup.to_dict(),
        "recorded_with": recorded_with(setup.device.kind).as_meta(),
        "software": {"labapp": labapp.__version__, "python": platform.python_version(),
                     "numpy": np.__version__, "scipy": scipy.__version__},
        "host": platform.node(), "created_at": time.time(),
    }


def create_session(setup: SessionSetup, out: Path,
                   fill: Callable[[SessionStore], None] | None = None) -> SessionStore:
    """A new session of the set-up, created whole (see SessionStore.create)."""
    truth = true_distances(setup.grid, setup.speaker)
    points = [(p.index, p.x, p.y, p.z, float(d), p.label)
              for p, d in zip(setup.grid.points, truth, strict=True)]
    return SessionStore.create(out, session_meta(setup), points, fill)


def resume_session(path: Path) -> tuple[SessionStore, SessionSetup]:
    store = SessionStore.open_for_recording(path)
    status = store.status()
    if status.status == "completed":
        store.close()
        raise SessionError(f"session {path} is already complete: nothing to resume.")
    setup = setup_from_dict(store.meta("setup"))
    # injected faults belong to the run that asked for them, not to its resumption
    return store, replace(setup, mock=replace(setup.mock, faults={}))


def procedure_for(setup: SessionSetup, store: SessionStore, driver: BaseDriver,
                  on_event: Callable[[Event], None],
                  confirm: Callable[..., Confirm] | None = None,
                  runs: tuple[EstimatorRun, ...] | None = None) -> GridProcedure:
    """runs: the estimators shown live with each capture (default: every one; () for none,
    when nobody looks at them, so the estimators never pace the recording)."""
    d = setup.device
    measurement = measurement_config(setup.ranging, d.name, d.trigger, d.ai_range_v, d.rx_name,
                                     d.loopback_channel, d.timeout_s, d.pfi)
    truth = {p[0]: p[4] for p in store.points()}
    mock = driver if isinstance(driver, MockUSB6212) else None
    return GridProcedure(store, driver, setup.ranging, measurement, setup.grid.visiting_order(),
                         setup.repetitions, truth, on_event,
                         # the virtual microphone moves itself; a real one is moved and confirmed
                         move=(lambda p: mock.set_receiver(p.xyz)) if mock else None,
                         confirm=None if mock else confirm,
                         runs=default_runs() if runs is None else runs)


def terminal_confirm(point: Any) -> Confirm:
    """With a real device: the operator moves the microphone and confirms in the terminal."""
    answer = input(f"Move the microphone to ({point.x:.2f}, {point.y:.2f}, {point.z:.2f}) m, "
                   "then press Enter (s = skip this point, q = stop): ").strip().lower()
    choices: dict[str, Confirm] = {"s": "skip", "q": "abort"}
    return choices.get(answer, "capture")


class TerminalProgress:
    """Prints a progress line per capture (with the ETA) and failures, to stderr."""

    def __init__(self) -> None:
        self.start = time.monotonic()
        self.first: int | None = None

    def __call__(self, event: Event) -> None:
        if isinstance(event, CaptureDone):
            if self.first is None:
                self.first = event.captured - 1
            done_here = event.captured - self.first
            rate = done_here / max(time.monotonic() - self.start, 1e-9)
            eta = (event.total - event.captured) / rate if rate > 0 else 0.0
            sys.stderr.write(f"\rcaptured {event.captured}/{event.total} "
                             f"({100 * event.captured / event.total:5.1f}%), "
                             f"{rate:6.1f} captures/s, about {eta:5.0f} s left ")
            sys.stderr.flush()
        elif isinstance(event, PointStarted) and event.position == 1:
            sys.stderr.write(f"recording {event.total} points\n")
        elif isinstance(event, Failed):
            sys.stderr.write(f"\nstopped: {event.reason}\n")
