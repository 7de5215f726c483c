"""Shared fixtures: the paper's configuration and an exact anechoic receiver."""

from __future__ import annotations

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
