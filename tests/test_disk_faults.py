"""Full and read-only disks: every command that writes says so in one sentence and leaves no
half-written file; a recording that fills its disk stays resumable.

The disks are small tmpfs mounts the test makes itself (root on Linux; skipped elsewhere),
and a fault-injecting open() that always runs."""

from __future__ import annotations

import builtins
import errno
import io
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from labapp.cli import main
from labapp.session.store import SessionStore


def one_sentence(capsys) -> str:
    err = capsys.readouterr().err.replace("\r", "\n").strip().splitlines()
    lines = [line for line in err if line.startswith("labapp: ")]
    assert len(lines) == 1 and lines[0] == err[-1] and "Traceback" not in "".join(err), err
    return lines[0]


def left_in(folder: Path) -> list[Path]:
    """Every file under folder, hidden ones too."""
    return sorted(p for p in folder.rglob("*") if p.is_file())


def assert_nothing_half_written(folder: Path) -> None:
    for path in left_in(folder):
        assert not path.name.startswith("."), path  # a temporary name: .NAME.partial
        assert path.stat().st_size > 0, path


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A 3 x 2 mock session, two windows per point (recorded once for the module)."""
    from conftest import SMALL_SETUP  # tests/ is on the path (rootdir conftest)

    folder = tmp_path_factory.mktemp("recorded")
    config = folder / "small.toml"
    config.write_text(SMALL_SETUP.format(repetitions=2, realtime="false", extra=""))
    session = folder / "s.labapp"
    assert main(["record", "--mock", "--config", str(config), "--out", str(session)]) == 0
    return session


def writers(session: Path, disk: Path) -> dict[str, list[str]]:
    """A command of each kind that writes, its output on `disk`."""
    return {"export-csv": ["export", str(session), "--format", "csv", "--out",
                           str(disk / "e.csv")],
            "export-npz": ["export", str(session), "--format", "npz", "--out",
                           str(disk / "e.npz")],
            "export-hdf5": ["export", str(session), "--format", "hdf5", "--out",
                            str(disk / "e.h5")],
            "calibrate": ["calibrate", str(session), "--points", "0", "1", "--out",
                          str(disk / "cal.json")],
            "sweep": ["sweep", str(disk / "sweep.wav"), "--duration", "2"],
            "replay": ["replay", str(session), "--out", str(disk / "o")]}


# --- a fault-injecting open(): always runs --------------------------------------------------

class _FullFile:
    """A file whose every write fails as on a full disk."""

    def __init__(self, fh: io.IOBase) -> None:
        self._fh = fh

    def write(self, data: object) -> int:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def __getattr__(self, name: str) -> object:
        return getattr(self._fh, name)

    def __enter__(self) -> _FullFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self._fh.close()

    def __iter__(self):
        return iter(self._fh)


@pytest.fixture
def full_folder(tmp_path, monkeypatch):
    """A folder every file opened for writing in fails to be written (open() wrapped)."""
    folder = tmp_path / "full"
    folder.mkdir()
    real_open = io.open

    def faulty_open(file, mode="r", *args, **kwargs):
        fh = real_open(file, mode, *args, **kwargs)
        writing = any(c in mode for c in "wax+")
        if writing and isinstance(file, (str, os.PathLike)) and \
                Path(file).resolve().is_relative_to(folder.resolve()):
            return _FullFile(fh)
        return fh

    monkeypatch.setattr(builtins, "open", faulty_open)
    monkeypatch.setattr(io, "open", faulty_open)
    return folder


@pytest.mark.parametrize("kind", ["export-csv", "export-npz", "calibrate", "sweep", "replay"])
def test_a_failing_write_is_one_sentence_and_leaves_no_file(recorded, full_folder, capsys,
                                                            kind):
    assert main(writers(recorded, full_folder)[kind]) == 2
    assert "cannot be written (No space left on device); nothing half-written is left" in \
        one_sentence(capsys)
    assert left_in(full_folder) == []


# --- small tmpfs disks the test mounts -----------------------------------------------------

def _mount(point: Path, options: str) -> bool:
    if sys.platform != "linux" or shutil.which("mount") is None:
        return False
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(point)],
                          capture_output=True)
    return done.returncode == 0


@pytest.fixture
def small_disk(tmp_path):
    """small_disk(size, read_only=False): a tmpfs of `size` mounted for the test (skipped
    where mounting is not allowed), unmounted afterwards."""
    mounted: list[Path] = []

    def make(size: str, read_only: bool = False) -> Path:
        point = tmp_path / f"disk{len(mounted)}"
        point.mkdir()
        if not _mount(point, f"size={size}" + (",ro" if read_only else "")):
            pytest.skip("cannot mount a tmpfs here (needs root on Linux)")
        mounted.append(point)
        return point

    yield make
    for point in mounted:
        subprocess.run(["umount", "-l", str(point)], capture_output=True)


def fill(path: Path) -> None:
    """Fill path's disk to the last byte."""
    with open(path, "wb", buffering=0) as fh:
        for size in (4096, 1):
            try:
                while True:
                    fh.write(b"x" * size)
            except OSError as exc:
                assert exc.errno == errno.ENOSPC


def remount(point: Path, options: str) -> None:
    subprocess.run(["mount", "-o", f"remount,{options}", str(point)], check=True)


@pytest.mark.parametrize("kind", ["export-csv", "export-npz", "export-hdf5", "calibrate",
                                  "sweep", "replay"])
def test_a_full_disk_is_one_sentence_and_nothing_is_half_written(recorded, small_disk, capsys,
                                                                 kind):
    disk = small_disk("64k")
    fill(disk / "filler")
    assert main(writers(recorded, disk)[kind]) == 2
    assert "cannot be written (No space left on device); nothing half-written is left" in \
        one_sentence(capsys)
    (disk / "filler").unlink()
    assert_nothing_half_written(disk)


@pytest.mark.parametrize("kind", ["export-csv", "export-hdf5", "calibrate", "sweep"])
def test_a_read_only_disk_is_one_sentence(recorded, small_disk, capsys, kind):
    disk = small_disk("1m", read_only=True)
    assert main(writers(recorded, disk)[kind]) == 2
    assert "cannot be written (Read-only file system)" in one_sentence(capsys)
    assert left_in(disk) == []


def test_an_import_onto_a_full_disk_is_one_sentence_and_creates_nothing(recorded, small_disk,
                                                                        capsys, tmp_path):
    bundle = tmp_path / "s.npz"
    assert main(["export", str(recorded), "--format", "npz", "--out", str(bundle)]) == 0
    disk = small_disk("64k")
    fill(disk / "filler")
    capsys.readouterr()
    assert main(["import", str(bundle), "--out", str(disk / "i.labapp")]) == 2
    assert f"session {disk / 'i.labapp'} cannot be created (database or disk is full): " \
           "nothing was created" in one_sentence(capsys)
    (disk / "filler").unlink()
    assert left_in(disk) == []


def test_a_session_on_a_full_disk_is_not_called_damaged(small_setup, small_disk, capsys):
    """A disk so full that SQLite cannot map the WAL's index: the session is fine."""
    disk = small_disk("64k")
    session = disk / "r.labapp"
    assert main(["record", "--mock", "--config", str(small_setup(repetitions=40)), "--out",
                 str(session)]) == 2
    assert "the captures stored before are kept" in one_sentence(capsys)
    assert main(["info", str(session)]) == 2
    assert f"{session} cannot be read now (disk I/O error): its disk is full or failing" in \
        one_sentence(capsys)
    remount(disk, "size=8m")
    assert main(["info", str(session)]) == 0


def test_a_recording_that_fills_its_disk_is_one_sentence_and_resumes(small_setup, small_disk,
                                                                     capsys):
    disk = small_disk("160k")
    session = disk / "r.labapp"
    config = small_setup(repetitions=40)  # 240 windows, 380 kB: more than the disk holds
    assert main(["record", "--mock", "--config", str(config), "--out", str(session)]) == 2
    sentence = one_sentence(capsys)
    assert f"session {session} cannot be written (database or disk is full)" in sentence
    assert f"labapp record --resume {session}" in sentence
    remount(disk, "size=4m")
    with SessionStore.open(session) as store:
        kept = store.count()
    assert 0 < kept < 240
    assert main(["record", "--resume", str(session)]) == 0
    with SessionStore.open(session) as store:
        assert store.status().status == "completed" and store.count() == 240
