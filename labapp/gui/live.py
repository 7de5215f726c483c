"""The Run tab's live estimates, computed in a process of their own (no Qt here).

Every estimator on every window costs tens of milliseconds of Python and numpy that hold the
interpreter's lock; run on a thread of the GUI's process they starved its event loop (stalls
of 150 to 900 ms while pyqtgraph painted). In a child process they cost the GUI nothing: the
recording thread waits for the answer without the lock. The process is started (spawn, as
labapp.jobs does) when a run starts; it also builds the mock's simulated room (driver_for).
"""

from __future__ import annotations

import pickle
from concurrent.futures import Future
from concurrent.futures.process import BrokenProcessPool
from typing import Any

import numpy as np

from drivers.base import BaseDriver, CaptureRecord
from labapp.config import RangingConfig
from labapp.gui.child import ChildProcess
from labapp.ranging.estimators import EstimatorRun
from labapp.setup import SessionSetup

_CHILD = ChildProcess()


def warm_up() -> Future[None]:
    """Start the process and its imports now (the first capture then waits less)."""
    return _CHILD.submit(_ready)


def _ready() -> None:
    import labapp.acquisition
    import labapp.ranging  # noqa: F401


def live_estimates(config: RangingConfig, record: CaptureRecord,
                   runs: tuple[EstimatorRun, ...]) -> tuple[dict[str, float], Any]:
    """(estimate per run label, the window's distance profile), in the child process."""
    return _CHILD.submit(_estimate, config, record, runs).result()


def _estimate(config: RangingConfig, record: CaptureRecord,
              runs: tuple[EstimatorRun, ...]) -> tuple[dict[str, float], Any]:
    from labapp.acquisition import compressor_for
    from labapp.ranging import estimate_distances

    comp = compressor_for(config, record)
    est = estimate_distances(comp, record.samples_v, runs) if runs else {}
    return {k: float(np.asarray(v)[0]) for k, v in est.items()}, comp.profile(record.samples_v)


def driver_for(setup: SessionSetup) -> BaseDriver:
    """The set-up's driver. The mock's simulated room takes seconds of Python to set up:
    it is built in the child process and handed back (pickled; a new driver holds no
    device); a real device's driver is made here, where it will talk to the hardware."""
    from labapp.record import build_driver

    if setup.device.kind != "mock":
        return build_driver(setup)
    try:
        return _CHILD.submit(build_driver, setup).result()
    except (BrokenProcessPool, OSError, pickle.PicklingError):
        return build_driver(setup)
