"""The realistic receive chain (acoustics.chain), its band-limited noise, and what labapp does
with such noise: the calibration measures its colour, fusion and the SNR read it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from labapp.acoustics.chain import RealisticChain
from labapp.acoustics.receivers import input_noise
from labapp.cli import main
from labapp.config import RangingConfig
from labapp.errors import ConfigError
from labapp.ranging.compression import PulseCompressor
from labapp.ranging.snr import noise_variance
from labapp.setup import MockSetup, load_setup

ROOT = Path(__file__).resolve().parents[1]
FS = 196e3


def _biquad(f: np.ndarray, numerator: list[float], w0: float, q: float) -> np.ndarray:
    s = 2j * np.pi * f
    return np.polyval(numerator, s) / (s * s + (w0 / q) * s + w0 * w0)


def test_the_chain_is_the_product_of_its_parts_scaled_to_a_peak_of_one():
    """Against the parts' transfer functions written out here: two second-order low-passes
    (tweeter, microphone resonance) and two band-pass stages, scaled to 1 at their peak over
    25..45 kHz."""
    chain = RealisticChain()
    f = np.linspace(25e3, 45e3, 401)  # the grid the chain takes its peak on
    w = {k: 2 * np.pi * v for k, v in (("spk", chain.speaker_rolloff_hz),
                                       ("mic", chain.mic_resonance_hz))}
    h = (_biquad(f, [w["spk"] ** 2], w["spk"], chain.speaker_rolloff_q)
         * _biquad(f, [w["mic"] ** 2], w["mic"], chain.mic_resonance_q))
    for centre, q in zip(chain.stage_centres_hz, chain.stage_q, strict=True):
        w0 = 2 * np.pi * centre
        h = h * _biquad(f, [w0 / q, 0.0], w0, q)
    h = h / np.max(np.abs(h))
    np.testing.assert_allclose(chain.response(f), h, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(chain.response(-f), np.conj(h), rtol=1e-9, atol=1e-9)
    peak = f[np.argmax(np.abs(h))]
    assert 33e3 < peak < 39e3  # the resonance lifts the band's upper middle
    assert abs(h[-1]) < 0.5  # and the tweeter's roll-off pulls 45 kHz down


def test_a_bad_chain_field_is_one_sentence_naming_it():
    with pytest.raises(ConfigError, match=r"^mock\.chain\.mic_resonance_q = 0\.1 is not "
                                          r"allowed: it must be a quality factor"):
        RealisticChain(mic_resonance_q=0.1)
    with pytest.raises(ConfigError, match=r"^mock\.chain\.stage_centres_hz = \[1\.0, 40000\.0\]"):
        RealisticChain(stage_centres_hz=(1.0, 40e3))


def test_the_input_noise_has_its_rms_and_is_band_limited():
    """input_noise_v is the RMS at the ADC; the bins outside the band, where labapp reads
    the noise, hold several times less of it than white noise of that RMS would."""
    chain = RealisticChain(input_noise_v=0.003)
    rng = np.random.default_rng(5)
    noise = np.array([input_noise(chain, 196, 1 / FS, rng) for _ in range(300)])
    assert np.sqrt(np.mean(noise ** 2)) == pytest.approx(0.003, rel=0.03)
    comp = PulseCompressor.from_config(RangingConfig())
    read = float(np.mean(noise_variance(comp, noise)))
    white = float(np.mean(noise_variance(comp, rng.normal(0, 0.003, noise.shape))))
    assert white == pytest.approx(0.003 ** 2, rel=0.1)
    assert read < 0.5 * 0.003 ** 2


def test_the_mock_hears_the_realistic_chain_by_default():
    assert MockSetup().receiver == "realistic"
    setup = load_setup(ROOT / "sessions" / "paper-room.toml")
    assert setup.mock.receiver == "realistic" and setup.mock.chain == RealisticChain()
    assert setup.mock.latency_s > 0 and setup.mock.jitter_s > 0


@pytest.fixture(scope="module")
def noisy_sessions(tmp_path_factory):
    """A calibration and a measurement session of the paper's room through the realistic
    chain at about 20 dB (10 mV of input noise), other seeds, 1.5 ms windows."""
    tmp = tmp_path_factory.mktemp("chain")
    text = (ROOT / "sessions" / "paper-room.toml").read_text(encoding="utf-8")
    text = text.replace("input_noise_v = 0.002 ", "input_noise_v = 0.010 ")
    text = text.replace("tau_rx_s = 0.001  ", "tau_rx_s = 0.0015 ")
    out = {}
    for name, seed in (("cal", 11), ("run", 12)):
        config = tmp / f"{name}.toml"
        config.write_text(text.replace("seed = 0 ", f"seed = {seed} "), encoding="utf-8")
        out[name] = tmp / f"{name}.labapp"
        assert main(["record", "--mock", "--config", str(config), "--out", str(out[name])]) == 0
    return out


def test_the_calibration_measures_the_noise_colour(noisy_sessions, tmp_path):
    """The ratio the calibration measures from its points' repeated windows is the one
    pure noise windows of the chain give (in-band variance over the out-of-band reading)."""
    cal = tmp_path / "cal.json"
    assert main(["calibrate", str(noisy_sessions["cal"]), "--points", "0", "15", "31", "47",
                 "62", "--out", str(cal)]) == 0
    measured = json.loads(cal.read_text())["correction"]["noise_ratio"]
    setup = load_setup(ROOT / "sessions" / "paper-room.toml")
    chain = RealisticChain(input_noise_v=0.010)
    rng = np.random.default_rng(1)
    n = round(1.5e-3 * FS)
    noise = np.array([input_noise(chain, n, 1 / FS, rng) for _ in range(400)])
    noise = noise + setup.mock.noise_v * rng.standard_normal(noise.shape)
    comp = PulseCompressor.from_config(RangingConfig(timing=setup.ranging.timing.__class__(
        tau_rx_s=1.5e-3)))
    truth = float(np.mean(noise ** 2) / np.mean(noise_variance(comp, noise)))
    assert truth > 2.0  # band-limited: the out-of-band reading is well short of it
    assert measured == pytest.approx(truth, rel=0.2)


def test_fusion_holds_with_band_limited_noise_calibrated_or_not(noisy_sessions, tmp_path,
                                                                monkeypatch):
    """At least 90 % of the points fuse coherently, uncalibrated (the closest pair of a
    point's windows measures its noise in band) and calibrated (the noise colour measured
    too); with the noise read out of band alone, as before, most fall back to the median."""
    import labapp.ranging.fusion as fusion

    cal = tmp_path / "cal.json"
    assert main(["calibrate", str(noisy_sessions["cal"]), "--points", "0", "15", "31", "47",
                 "62", "--out", str(cal)]) == 0

    def coherent(*extra: str) -> float:
        out = tmp_path / f"out{len(list(tmp_path.iterdir()))}"
        assert main(["replay", str(noisy_sessions["run"]), *extra, "--estimators", "adaptive",
                     "--out", str(out)]) == 0
        return float(np.mean(pd.read_csv(out / "run_points.csv")["fusion"] == "coherent"))

    assert coherent() >= 0.9
    assert coherent("--calibration", str(cal)) >= 0.9
    monkeypatch.setattr(fusion, "_in_band_noise", lambda aligned: 0.0)
    assert coherent() < 0.5


def test_calibrate_refuses_a_calibration_its_own_points_say_does_harm(noisy_sessions, tmp_path,
                                                                      monkeypatch, capsys):
    """When, each point left out of the fit in turn, the calibrated estimates are worse than
    none, nothing is written and one sentence says why; --force writes it."""
    from labapp.session import calibration

    made = calibration.make_calibration

    def harmful(session, points=None):
        cal = made(session, points)
        cv = cal.cross_validation
        worse = calibration.CrossValidation(cv.points, cv.uncalibrated_m,
                                            tuple(e + 0.01 for e in cv.uncalibrated_m))
        return calibration.replace(cal, cross_validation=worse)

    monkeypatch.setattr(calibration, "make_calibration", harmful)
    out = tmp_path / "cal.json"
    args = ["calibrate", str(noisy_sessions["cal"]), "--points", "0", "31", "62", "--out",
            str(out)]
    assert main(args) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"labapp: {out} was not written: left out of the fit one at a time,")
    assert "no better than none (--force writes it all the same)." in err
    assert len(err.splitlines()) == 1 and not out.exists()
    assert main([*args, "--force"]) == 0 and out.exists()


def test_wake_steps_record_each_repetition_at_its_own_wake_up_instant(tmp_path):
    """session.wake_steps = 4: every repetition of a point at 4 instants, from the set-up's
    wake-up down to 1 ms after the farthest point's direct path arrives, so a near point
    hears 4 parts of the band; the session stores each capture's instant."""
    from labapp.session.session import Session

    text = (ROOT / "sessions" / "paper-room.toml").read_text(encoding="utf-8")
    text = text.replace("# wake_steps = 12 ", "wake_steps = 4 ").replace(
        "repetitions = 3 ", "repetitions = 2 ")
    text = text.replace("x_m = [2.66, 2.34, 2.04, 1.73, 1.42, 1.13, 0.81, 0.51, 0.20]",
                        "x_m = [2.66, 2.34]").replace(
        "y_m = [2.13, 1.83, 1.52, 1.22, 0.92, 0.61, 0.31]", "y_m = [2.13]")
    config = tmp_path / "wake.toml"
    config.write_text(text, encoding="utf-8")
    setup = load_setup(config)
    delays = setup.wake_delays_s()
    assert len(delays) == 4 and delays[0] == setup.ranging.wake_delay_s
    assert np.all(np.diff(delays) < 0)
    out = tmp_path / "wake.labapp"
    assert main(["record", "--mock", "--config", str(config), "--out", str(out)]) == 0
    session = Session.load(out)
    farthest = float(session.points["true_distance_m"].max()) / setup.ranging.sound_speed_mps
    assert delays[-1] == pytest.approx(farthest + 1e-3)
    cap = session.captures
    assert len(cap.ids) == 2 * 2 * 4
    for point in (0, 1):
        instants = cap.trigger_instant_s[cap.point_idx == point]
        np.testing.assert_allclose(np.sort(np.unique(np.round(instants, 7)))[::-1],
                                   np.round(delays, 7), atol=2e-5)  # on the AO clock's grid
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("wake_steps = 4 ", "wake_steps = 0 "), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"^session\.wake_steps = 0 is not allowed"):
        load_setup(bad)


def test_a_calibration_holds_for_its_chain_and_latency_not_its_noise_level():
    from dataclasses import replace

    from labapp.session.calibration import hardware

    setup = load_setup(ROOT / "sessions" / "paper-room.toml")
    chain = setup.mock.chain
    louder = replace(setup, mock=replace(setup.mock, chain=replace(chain, input_noise_v=0.02)))
    other = replace(setup, mock=replace(setup.mock, chain=replace(chain, mic_resonance_q=5.0)))
    later = replace(setup, mock=replace(setup.mock, latency_s=5e-6))
    assert hardware(louder) == hardware(setup)
    assert hardware(other)["mock.chain"] != hardware(setup)["mock.chain"]
    assert hardware(later)["mock.latency_s"] != hardware(setup)["mock.latency_s"]
    assert hardware(setup)["mock.chain"]["stage_q"] == [1.4, 1.4]  # as JSON stores it
