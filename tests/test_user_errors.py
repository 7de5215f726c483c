"""Errors a user can cause are one sentence with exit status 2 (or, for an option, argparse's
usage line and one sentence), found before any long work; and rt60 reads any WAV encoding of
the same impulse response to the same reverberation time."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import one_sentence, option_error  # tests/ is on the path
from scipy.io import wavfile

from labapp.acoustics import rt60
from labapp.cli import build_parser, main

FS = 48_000


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A small session, imported from a bundle (faster than recording one)."""
    folder = tmp_path_factory.mktemp("session")
    rng = np.random.default_rng(0)
    n = 4
    np.savez(folder / "b.npz", samples=rng.standard_normal((n, 196)) * 0.01,
             fs_hz=196_000.0, mic_xyz=np.column_stack([1.0 + 0.3 * np.arange(n), np.ones(n),
                                                        np.ones(n)]),
             speaker_xyz=[3.05, 2.2, 1.0], chirp_f_start_hz=45_000.0, chirp_f_stop_hz=25_000.0,
             chirp_duration_s=0.03, wake_delay_s=0.029, sound_speed_mps=340.0,
             room_xyz=[6.0, 4.27, 3.41])
    assert main(["import", str(folder / "b.npz"), "--out", str(folder / "s.labapp")]) == 0
    return folder / "s.labapp"


# 1. a reader that leaves early --------------------------------------------------------------

def test_a_pipe_closed_early_is_no_traceback():
    """`labapp estimators --json | head -1`: the reader is gone before the JSON is written."""
    child = subprocess.Popen(
        [sys.executable, "-c", "import sys; from labapp.cli import main; sys.exit(main())",
         "estimators", "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    child.stdout.close()  # long before the child has imported labapp
    err = child.stderr.read()
    assert child.wait(timeout=120) == 141  # as a tool killed by SIGPIPE
    assert err == b""


# 2. replay --out an existing file ---------------------------------------------------------

@pytest.mark.parametrize("below", ["", "sub"])
def test_replay_into_an_existing_file_is_one_sentence(session, tmp_path, capsys, below):
    (tmp_path / "afile").write_text("keep")
    out = tmp_path / "afile" / below if below else tmp_path / "afile"
    assert main(["replay", str(session), "--estimators", "maximum", "--out", str(out)]) == 2
    message = one_sentence(capsys)
    assert f"--out {out} is not allowed: {tmp_path / 'afile'} is an existing file" in message
    assert (tmp_path / "afile").read_text() == "keep"


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs Linux's /proc")
def test_replay_into_a_folder_it_cannot_write_is_one_sentence(session, capsys):
    """/proc exists and is a folder, but no file can be made in it (as a read-only mount):
    the replay stops before any work, not with a traceback after it."""
    assert main(["replay", str(session), "--estimators", "maximum", "--out", "/proc"]) == 2
    message = one_sentence(capsys)
    assert message.startswith("labapp: --out /proc is not allowed: no file can be written in")
    assert message.endswith("; give a folder you can write to.")


# 3. sweep and export into a folder that does not exist yet --------------------------------

def test_sweep_makes_the_folder_it_writes_into(tmp_path):
    out = tmp_path / "new" / "deeper" / "sweep.wav"
    assert main(["sweep", str(out), "--duration", "0.5"]) == 0
    assert wavfile.read(out)[1].size == FS // 2


@pytest.mark.parametrize("fmt", ["csv", "npz", "hdf5"])
def test_export_makes_the_folder_it_writes_into(session, tmp_path, fmt):
    out = tmp_path / "new" / "deeper" / f"s.{fmt}"
    assert main(["export", str(session), "--format", fmt, "--out", str(out)]) == 0
    assert out.is_file()


def test_npz_export_writes_the_very_file_named(session, tmp_path):
    """numpy appends .npz to a path of another suffix; the export writes what --out names."""
    out = tmp_path / "bundle.dat"
    assert main(["export", str(session), "--format", "npz", "--out", str(out)]) == 0
    assert out.is_file() and not (tmp_path / "bundle.dat.npz").exists()
    assert set(np.load(out).files) >= {"samples", "fs_hz"}


@pytest.mark.parametrize("argv", [["export", "{s}", "--format", "csv", "--out", "{f}/x.csv"],
                                  ["import", "{b}", "--out", "{f}/x.labapp"],
                                  ["sweep", "{f}/x.wav"]])
def test_a_file_where_a_folder_must_be_is_one_sentence(session, tmp_path, capsys, argv):
    (tmp_path / "afile").write_text("keep")
    fill = {"s": session, "b": session.parent / "b.npz", "f": tmp_path / "afile"}
    assert main([a.format(**fill) for a in argv]) == 2
    assert f"{tmp_path / 'afile'} is" in one_sentence(capsys)


# 4. rt60 with an empty sweep ---------------------------------------------------------------

def test_an_empty_sweep_is_one_sentence(tmp_path, capsys):
    wavfile.write(tmp_path / "rec.wav", FS, decaying_noise(0.8, 0)[: FS])
    wavfile.write(tmp_path / "empty.wav", FS, np.zeros(0, dtype=np.float32))
    assert main(["rt60", str(tmp_path / "rec.wav"), "--sweep", str(tmp_path / "empty.wav")]) == 2
    assert (f"--sweep {tmp_path / 'empty.wav'} is empty or silent (0 samples)"
            in one_sentence(capsys))


# 5. options accepted silently but wrong --------------------------------------------------

@pytest.mark.parametrize(("option", "value", "allowed"), [
    ("--adc-bits", "0", "from 1 to 24"), ("--adc-bits", "-1", "from 1 to 24"),
    ("--adc-bits", "100", "from 1 to 24"), ("--adc-bits", "12.5", "from 1 to 24"),
    ("--predict-alpha", "1.5", "from 0 up to (not including) 1"),
    ("--predict-alpha", "1", "from 0 up to (not including) 1"),
    ("--predict-alpha", "-0.1", "from 0 up to (not including) 1"),
    ("--predict-alpha", "nan", "from 0 up to (not including) 1"),
    ("--sound-speed", "10", "from 250 to 400 m/s"), ("--sound-speed", "inf", "250 to 400"),
])
def test_replay_options_are_checked_when_parsed(session, tmp_path, capsys, option, value,
                                                allowed):
    message = option_error(capsys, ["replay", str(session), "--out", str(tmp_path / "o"),
                                    option, value])
    assert f"argument {option}: {value!r} is not allowed" in message and allowed in message
    assert not (tmp_path / "o").exists()  # refused before the replay began
    # the limits themselves are allowed
    parse = build_parser().parse_args
    args = parse(["replay", "s", "--adc-bits", "1", "--predict-alpha", "0", "--sound-speed",
                  "250"])
    assert (args.adc_bits, args.predict_alpha, args.sound_speed) == (1, 0.0, 250.0)
    args = parse(["replay", "s", "--adc-bits", "24", "--predict-alpha", "0.99", "--sound-speed",
                  "400"])
    assert (args.adc_bits, args.predict_alpha, args.sound_speed) == (24, 0.99, 400.0)


@pytest.mark.parametrize("room", [["6", "-4", "3"], ["0", "4", "3"], ["6", "4", "nan"]])
def test_rt60_room_lengths_must_be_positive(tmp_path, capsys, room):
    wavfile.write(tmp_path / "ir.wav", FS, decaying_noise(0.8, 0))
    bad = next(v for v in room if not float(v) > 0)
    message = option_error(capsys, ["rt60", str(tmp_path / "ir.wav"), "--room", *room])
    assert f"argument --room: {bad!r} is not allowed: give a number > 0" in message


def test_a_stereo_wav_is_analysed_on_its_first_channel_and_says_so(tmp_path, capsys):
    ir = decaying_noise(0.8, 0)
    wavfile.write(tmp_path / "mono.wav", FS, ir)
    wavfile.write(tmp_path / "stereo.wav", FS, np.stack([ir, 0.1 * ir[::-1]], axis=1))
    assert main(["rt60", str(tmp_path / "mono.wav"), "--bands", "2000", "--json"]) == 0
    mono = json.loads(capsys.readouterr().out)["bands"]
    assert main(["rt60", str(tmp_path / "stereo.wav"), "--bands", "2000", "--json"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["bands"] == mono
    assert captured.err.strip() == (f"labapp: warning: {tmp_path / 'stereo.wav'} has 2 "
                                    "channels: only the first is analysed.")
    rt60_help = build_parser()._subparsers._group_actions[0].choices["rt60"].format_help()
    assert "analysed on its first channel only" in " ".join(rt60_help.split())


# 6. the same impulse response in any WAV encoding -----------------------------------------

T60 = 0.8


def decaying_noise(t60: float, seed: int, seconds: float = 2.5) -> np.ndarray:
    """The analytic truth: white noise whose energy decays 60 dB every t60 seconds, peak 0.9,
    and no noise floor (a quiet room, or a simulation)."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(FS * seconds)) / FS
    ir = rng.standard_normal(t.size) * 10 ** (-3 * t / t60)
    return (0.9 * ir / np.abs(ir).max()).astype(np.float32)


def encodings(ir: np.ndarray) -> dict[str, np.ndarray]:
    pcm16 = np.round(ir * 32767).astype(np.int16)
    pad = np.zeros(FS // 2)
    return {"float": ir, "pcm16": pcm16, "float padded": np.r_[ir, pad].astype(np.float32),
            "pcm16 padded": np.r_[pcm16, pad].astype(np.int16)}


def test_the_same_ir_as_float_16_bit_pcm_or_zero_padded_gives_the_same_rt60(tmp_path, capsys):
    bands = [2000.0, 4000.0, 8000.0]
    results = {}
    for name, data in encodings(decaying_noise(T60, 0)).items():
        path = tmp_path / f"{name}.wav"
        wavfile.write(path, FS, data)
        assert main(["rt60", str(path), "--json", "--bands", *map(str, bands)]) == 0, name
        results[name] = json.loads(capsys.readouterr().out)["bands"]
    for name, got in results.items():
        for band, ref in zip(got, results["float"], strict=True):
            for t in ("t20_s", "t30_s"):
                assert band[t] == pytest.approx(T60, rel=0.05), (name, band)
                assert band[t] == pytest.approx(ref[t], rel=0.01), (name, band)


def test_pcm_is_read_at_full_scale_one(tmp_path):
    wavfile.write(tmp_path / "i16.wav", FS, np.array([-32768, 0, 16384], dtype=np.int16))
    wavfile.write(tmp_path / "u8.wav", FS, np.array([0, 128, 192], dtype=np.uint8))
    assert rt60.read_wav(tmp_path / "i16.wav")[0].tolist() == [-1.0, 0.0, 0.5]
    assert rt60.read_wav(tmp_path / "u8.wav")[0].tolist() == [-1.0, 0.0, 0.5]  # offset binary
