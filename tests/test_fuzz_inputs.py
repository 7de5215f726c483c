"""Property-based tests: whatever file a user hands to the importers or to rt60, the result is
a session / a result, or one UserError sentence (exit 2), never another exception."""

from __future__ import annotations

import contextlib
import io
import struct
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.io import savemat, wavfile

from labapp.acoustics import rt60
from labapp.cli import main
from labapp.errors import UserError

FUZZ = settings(max_examples=50, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def run(*argv: str, names: tuple[str, ...] = ()) -> int:
    """labapp ARGV, its output captured: 0, or 2 with one sentence on stderr. An uncaught
    exception fails the test, and so does a numerical warning (it would print lines beside
    the one sentence). The sentence is one line, "labapp: ...", no traceback, and names the
    problem: one of `names` (the file, or the part of it that is wrong)."""
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err), \
            warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        warnings.simplefilter("error", np.exceptions.ComplexWarning)
        status = main(list(argv))
    assert status in (0, 2), status
    if status == 2:
        check_sentence(err.getvalue(), names)
    return status


def check_sentence(stderr: str, names: tuple[str, ...]) -> str:
    """The one sentence a refused input prints, checked as run() promises (after any
    warnings: "labapp: warning: ..." lines about what was read before it was refused)."""
    lines = [line for line in stderr.strip().splitlines()
             if not line.startswith("labapp: warning: ")]
    assert len(lines) == 1, stderr
    sentence = lines[0]
    assert sentence.startswith("labapp: ") and "Traceback" not in sentence, sentence
    assert len(sentence.split(": ", 1)[1]) > 10, sentence  # says something
    assert any(name in sentence for name in names), (sentence, names)
    return sentence


def test_the_sentence_check_refuses_what_is_not_one_sentence():
    for stderr in ("Traceback (most recent call last):\n  File x\nValueError: x\n",
                   "labapp: b.npz is not a readable bundle.\nlabapp: and a second line\n",
                   "ValueError: b.npz\n", "labapp: something went wrong somewhere.\n", ""):
        with pytest.raises(AssertionError):
            check_sentence(stderr, ("b.npz", "bundle"))
    assert check_sentence("labapp: b.npz is not a readable NPZ bundle (bad).\n", ("b.npz",))


BUNDLE_NAMES = ("b.npz", "bundle")  # the file, or the key: "bundle key 'fs_hz' ..."


# --- the NPZ bundle ---------------------------------------------------------------------------

def valid_bundle(n: int = 4, samples: int = 196) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {"samples": rng.standard_normal((n, samples)) * 0.01,
            "fs_hz": np.array(196_000.0), "mic_xyz": np.column_stack(
                [1.0 + 0.3 * np.arange(n), np.ones(n), np.ones(n)]),
            "speaker_xyz": np.array([3.05, 2.2, 1.0]), "chirp_f_start_hz": np.array(45_000.0),
            "chirp_f_stop_hz": np.array(25_000.0), "chirp_duration_s": np.array(0.03),
            "wake_delay_s": np.array(0.029), "sound_speed_mps": np.array(340.0),
            "room_xyz": np.array([6.0, 4.27, 3.41]), "point_index": np.arange(n),
            "adc_bits": np.array(12), "front_end_band_hz": np.array([25_000.0, 45_000.0])}


KEYS = [*valid_bundle(), "temperature_c", "junk"]
DTYPES = st.sampled_from(["<f8", "<f4", "<i8", "<i2", "|u1", "|b1", "<c16", "<U3", "|S2",
                          "<M8[s]"])
ARRAYS = DTYPES.flatmap(lambda dt: hnp.arrays(
    np.dtype(dt), hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=5)))
NUMBERS = st.floats(allow_nan=True, allow_infinity=True) | st.integers(-10**6, 10**6)
SCALARS = NUMBERS.map(np.array)


def test_the_valid_bundle_imports(tmp_path):
    np.savez(tmp_path / "b.npz", **valid_bundle())
    assert run("import", str(tmp_path / "b.npz"), "--out", str(tmp_path / "s.labapp")) == 0


@FUZZ
@given(content=st.binary(max_size=600) | st.binary(max_size=600).map(lambda b: b"PK\x03\x04" + b)
       | st.binary(max_size=600).map(lambda b: b"\x93NUMPY\x01\x00" + b))
def test_any_bytes_as_a_bundle_are_imported_or_one_sentence(content):
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "b.npz").write_bytes(content)
        run("import", str(Path(tmp) / "b.npz"), "--out", str(Path(tmp) / "s.labapp"),
            names=BUNDLE_NAMES)


@FUZZ
@example(drop=set(), replace={"fs_hz": np.array(0.0)}, n=1, samples=8)  # found: 1 / fs
@example(drop=set(), replace={"fs_hz": np.array("abc")}, n=1, samples=8)  # found: float("abc")
@given(drop=st.sets(st.sampled_from(KEYS)),
       replace=st.dictionaries(st.sampled_from(KEYS), ARRAYS | SCALARS, max_size=4),
       n=st.integers(1, 3), samples=st.integers(1, 300))
def test_any_bundle_keys_and_arrays_are_imported_or_one_sentence(drop, replace, n, samples):
    bundle = {k: v for k, v in valid_bundle(n, samples).items() if k not in drop}
    bundle.update(replace)
    with tempfile.TemporaryDirectory() as tmp:
        np.savez(Path(tmp) / "b.npz", **bundle)
        if run("import", str(Path(tmp) / "b.npz"), "--out", str(Path(tmp) / "s.labapp"),
               names=BUNDLE_NAMES) == 0:
            run("info", str(Path(tmp) / "s.labapp"))  # an imported session opens


def test_a_plain_npy_array_is_one_sentence(tmp_path):
    """np.load of a .npy gives an array, not the key -> array mapping of an NPZ."""
    with open(tmp_path / "b.npz", "wb") as fh:
        np.save(fh, np.zeros(3))
    assert run("import", str(tmp_path / "b.npz"), "--out", str(tmp_path / "s.labapp"),
               names=BUNDLE_NAMES) == 2


# --- the MATLAB folder ------------------------------------------------------------------------

SETUP_TOML = ("fs_hz = 196000.0\nchirp_f_start_hz = 45000.0\nchirp_f_stop_hz = 25000.0\n"
              "chirp_duration_s = 0.03\nwake_delay_s = 0.029\nspeaker_xyz = [3.05, 2.2, 1.0]\n"
              "sound_speed_mps = 340.0\nroom_xyz = [6.0, 4.27, 3.41]\n")
TOML_VALUES = st.sampled_from(['"text"', "true", "[]", "[1, 2]", '["a"]', "{ a = 1 }",
                               "1979-05-27", "nan", "inf", "-1", "0", "1e400", "12", "[[1.0]]",
                               "[1.0, 2.0, 3.0]"])
TOML_KEYS = st.sampled_from(["fs_hz", "chirp_f_start_hz", "chirp_f_stop_hz", "chirp_duration_s",
                             "wake_delay_s", "speaker_xyz", "sound_speed_mps", "temperature_c",
                             "room_xyz", "adc_bits", "front_end_band_hz", "samples", "mic_xyz",
                             "point_index", "other"])
CSV_CELLS = st.sampled_from(["p0.mat", "p1.mat", "missing.mat", "", "..", "setup.toml",
                             "1.0", "-2", "nan", "x", "0", "1e999", "3"])


@st.composite
def mat_folders(draw):
    """points.csv, setup.toml and the .mat files: each valid, edited, or random."""
    setup = draw(st.one_of(
        st.just(SETUP_TOML),
        st.lists(st.tuples(TOML_KEYS, TOML_VALUES), max_size=4).map(
            lambda kv: SETUP_TOML + "".join(f"{k} = {v}\n" for k, v in kv)),
        st.binary(max_size=200).map(lambda b: b.decode("latin-1"))))
    setup_bytes = draw(st.sampled_from([setup.encode("utf-8", "surrogatepass"),
                                        setup.encode("latin-1", "replace") + b"\xff\xfe"]))
    header = draw(st.sampled_from(["file,x,y,z", "file,x,y,z,point", "file,x", "x,y,z", ""]))
    rows = draw(st.lists(st.lists(CSV_CELLS, min_size=0, max_size=6).map(",".join),
                         max_size=4))
    good = [f"p{i}.mat,{1.0 + 0.3 * i},1.0,1.0" for i in range(2)]
    points = "\n".join([header, *draw(st.sampled_from([good, rows, good + rows]))])
    points_bytes = points.encode() + draw(st.sampled_from([b"", b"\n\xff\xfe,\x00"]))
    mats = {}
    for name in ("p0.mat", "p1.mat"):
        mats[name] = draw(st.one_of(
            st.just({"window": np.ones((196, 1))}),
            st.dictionaries(st.sampled_from(["window", "b", "c"]), ARRAYS, max_size=3),
            st.binary(max_size=300)))
    return setup_bytes, points_bytes, mats


@FUZZ
@given(folder=mat_folders())
def test_any_matlab_folder_is_imported_or_one_sentence(folder):
    setup, points, mats = folder
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "mat"
        src.mkdir()
        (src / "setup.toml").write_bytes(setup)
        (src / "points.csv").write_bytes(points)
        for name, content in mats.items():
            if isinstance(content, bytes):
                (src / name).write_bytes(content)
            else:
                try:
                    savemat(src / name, content)
                except (ValueError, TypeError):  # what savemat itself cannot write
                    (src / name).write_bytes(b"")
        # the folder, one of its files (points.csv, a row of it, setup.toml, a .mat file), or
        # the bundle the folder becomes (its keys, its set-up)
        if run("import", str(src), "--out", str(Path(tmp) / "s.labapp"),
               names=(str(src), "bundle", "points.csv")) == 0:
            run("info", str(Path(tmp) / "s.labapp"))


# --- WAV files for rt60 -----------------------------------------------------------------------

def wav_bytes(fmt: int, channels: int, rate: int, bits: int, payload: bytes,
              declared: int | None = None, block_align: int | None = None) -> bytes:
    """A RIFF/WAVE file with any header fields, right or wrong."""
    block = block_align if block_align is not None else channels * max(bits // 8, 1)
    fmt_chunk = struct.pack("<HHIIHH", fmt, channels, rate, rate * block & 0xFFFFFFFF,
                            block & 0xFFFF, bits)
    size = len(payload) if declared is None else declared
    body = b"WAVE" + b"fmt " + struct.pack("<I", 16) + fmt_chunk + b"data" + struct.pack(
        "<I", size & 0xFFFFFFFF) + payload
    return b"RIFF" + struct.pack("<I", len(body)) + body


WAV_NAMES = ("x.wav", "recording", "sweep", "impulse response", "band")  # what is wrong


@FUZZ
@given(content=st.binary(max_size=400) | st.builds(
    wav_bytes, fmt=st.sampled_from([0, 1, 3, 6, 7, 0xFFFE]), channels=st.integers(0, 4),
    rate=st.sampled_from([0, 1, 8000, 48000, 2**32 - 1]),
    bits=st.sampled_from([0, 1, 8, 12, 16, 24, 32, 64]), payload=st.binary(max_size=400),
    declared=st.none() | st.integers(0, 2**32 - 1),
    block_align=st.none() | st.integers(0, 17)))
def test_any_wav_bytes_are_read_or_one_sentence(content):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "x.wav"
        path.write_bytes(content)
        try:
            data, fs = rt60.read_wav(path)
        except UserError:
            return
        assert data.ndim == 1 and data.dtype == float and np.all(np.isfinite(data)) and fs > 0
        run("rt60", str(path), "--bands", "1000", names=WAV_NAMES)


@FUZZ
@given(data=st.sampled_from(["<f4", "<f8", "<i2", "<i4", "|u1", "<i8"]).flatmap(
    lambda dt: hnp.arrays(np.dtype(dt), st.one_of(st.integers(0, 3000).map(lambda n: (n,)),
                                                  st.tuples(st.integers(0, 3000),
                                                            st.integers(1, 3))))),
       rate=st.sampled_from([1, 2000, 8000, 48000]))
def test_any_wav_samples_and_channels_give_bands_or_one_sentence(data, rate):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "x.wav"
        wavfile.write(path, rate, data)
        run("rt60", str(path), "--bands", "250", "1000", names=WAV_NAMES)
        run("rt60", str(path), "--sweep", str(path), "--bands", "250", names=WAV_NAMES)
