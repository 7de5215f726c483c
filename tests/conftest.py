"""Shared fixtures: the paper's configuration and an exact anechoic receiver."""

from __future__ import annotations

import os

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")  # GUI tests run without a display

import numpy as np
import pytest

from labapp.config import RangingConfig
from labapp.ranging import PulseCompressor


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
