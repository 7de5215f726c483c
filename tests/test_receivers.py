"""Receivers labapp does not model (acoustics/receivers.py): their semantics and the mock."""

from dataclasses import replace
from pathlib import Path

import numpy as np

from labapp.acoustics.receivers import RECEIVERS, ForeignReceiver
from labapp.simulate.scene import Scene

RX = np.array([[4.0, 2.5, 1.0]])


def test_latency_reads_the_record_later():
    """A latency of L samples the same receiver L later (the processing assumes the nominal
    instants), exactly: the pressure is closed form at any time."""
    scene = Scene("physical", 0.3)
    t = scene.sample_times_s()
    late = ForeignReceiver("late", order=4, latency_s=7e-6).windows(scene.channel(), RX, t)
    shifted = ForeignReceiver("on time", order=4).windows(scene.channel(), RX, t + 7e-6)
    assert np.allclose(late, shifted, rtol=0, atol=1e-12 * np.abs(shifted).max())


def test_resonance_is_unity_at_its_frequency():
    plain, resonant = ForeignReceiver("p"), ForeignReceiver("r", resonance_hz=40e3, q=8.0)
    f = np.array([40e3, 25e3])
    ratio = resonant.response(f) / plain.response(f)
    assert abs(ratio[0] - 1) < 1e-12
    # far from resonance: |(w0/q) s / (s^2 + (w0/q) s + w0^2)| = 1 / |1 + j q (f/f0 - f0/f)|
    expected = 1 / abs(1 + 1j * 8.0 * (25 / 40 - 40 / 25))
    assert abs(abs(ratio[1]) - expected) < 1e-12


def test_mock_hears_the_configured_receiver():
    from labapp.acquisition import ao_volts
    from labapp.setup import load_setup
    from labapp.simulated_room import mock_room

    setup = load_setup(Path(__file__).resolve().parents[1] / "sessions" / "paper-room.toml")
    setup = replace(setup, mock=replace(setup.mock, noise_v=0.0))
    r = setup.ranging
    times = r.wake_delay_s + np.arange(r.window_samples) / r.acquisition.ai_rate_hz
    drive = ao_volts(r)
    heard = {}
    for name in ("model", "butter8"):
        mic = mock_room(replace(setup, mock=replace(setup.mock, receiver=name)))
        heard[name] = mic(drive, r.acquisition.ao_rate_hz, times, (2.0, 1.5, 1.0))
    direct = RECEIVERS["butter8"].windows(
        mock_room(setup).channel, np.array([2.0, 1.5, 1.0]), times)[0]
    scale = mock_room(setup).gain * r.chirp.amplitude_v / 2.5
    assert np.allclose(heard["butter8"], scale * direct)
    assert np.linalg.norm(heard["butter8"] - heard["model"]) > 0.3 * np.linalg.norm(
        heard["model"])
