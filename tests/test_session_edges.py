"""The edges of a session: a SIGKILL at any moment (its creation included) is resumable and
loses no capture; a closed session is one file, and reading one never creates files beside
it."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from labapp.cli import main
from labapp.session.lock import lock_path
from labapp.session.store import SessionError, SessionStore

MOMENTS = 20
POINTS, REPETITIONS = 6, 8  # 48 captures at the device's pace


def _recorder(config: Path, session: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "labapp.cli", "record", "--mock",
                             "--config", str(config), "--out", str(session)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _kill_when(proc: subprocess.Popen, session: Path, moment: float | None) -> float:
    """SIGKILL `moment` seconds after the session's first file (the temporary one of its
    creation) appears, or (None) the instant it appears; returns when that file appeared."""
    deadline = time.monotonic() + 60
    appeared = None
    while proc.poll() is None and time.monotonic() < deadline:
        if appeared is None and (session.exists()
                                 or any(session.parent.glob(f".{session.name}.*"))):
            appeared = time.monotonic()
        if appeared is not None and (moment is None or time.monotonic() - appeared >= moment):
            break
        time.sleep(0.0005 if appeared is None else 0.002)
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    return appeared or time.monotonic()


def _windows(session: Path) -> dict[tuple[int, int], bytes]:
    with SessionStore.open(session) as store:
        cap = store.captures()
    return {(int(p), int(r)): w.tobytes()
            for p, r, w in zip(cap.point_idx, cap.repetition, cap.windows, strict=True)}


def test_sigkill_at_twenty_moments_loses_nothing(small_setup, tmp_path, capsys):
    config = small_setup(repetitions=REPETITIONS, realtime=True)
    total = POINTS * REPETITIONS
    reference = tmp_path / "reference.labapp"
    appeared = _kill_when(_recorder(config, reference), reference, moment=120.0)  # no kill
    whole_run_s = time.monotonic() - appeared  # from the creation's first file to the end
    assert _windows(reference).keys() == {(p, r) for p in range(POINTS)
                                          for r in range(REPETITIONS)}
    rng = np.random.default_rng(13)
    moments: list[float | None] = [None] * 5 + list(rng.uniform(0, whole_run_s, MOMENTS - 5))
    outcomes = {"no session yet": 0, "interrupted": 0, "completed": 0}
    for k, moment in enumerate(moments):
        session = tmp_path / f"k{k}.labapp"
        _kill_when(_recorder(config, session), session, moment)
        if not session.exists():
            # killed before the session was given its name: the same command starts it anew
            outcomes["no session yet"] += 1
            assert main(["record", "--mock", "--config", str(config), "--out",
                         str(session)]) == 0
        else:
            with SessionStore.open(session) as store:
                status = store.status().status
            assert status in ("interrupted", "completed"), (moment, status)
            outcomes[status] += 1
            before = _windows(session)
            if status == "interrupted":
                assert main(["record", "--resume", str(session)]) == 0
            after = _windows(session)
            assert all(after[key] == window for key, window in before.items())  # none lost
        with SessionStore.open(session) as store:
            assert store.status().status == "completed"
            assert store.count(include_superseded=True) == store.count() == total  # no twins
        assert _windows(session).keys() == _windows(reference).keys()
        assert not lock_path(session).exists()
        assert sorted(p.name for p in tmp_path.glob(f"k{k}.*")) == [session.name]
        assert not list(tmp_path.glob(f".k{k}.*"))
    capsys.readouterr()
    print(f"SIGKILL at {MOMENTS} moments of a {whole_run_s:.1f} s recording (from its first "
          f"file to its end): {outcomes}")
    assert sum(outcomes.values()) == MOMENTS


@pytest.mark.parametrize("command", ["resume", "status"])
def test_a_live_recorder_is_told_from_a_dead_one(small_setup, tmp_path, command):
    """The recorder lock, not a pid: while the lock is held the session is 'running' and a
    resume is refused; the moment its holder is gone, it is 'interrupted'."""
    session = tmp_path / "s.labapp"
    assert main(["record", "--mock", "--config", str(small_setup(repetitions=1)),
                 "--out", str(session)]) == 0
    holder = SessionStore.open_for_recording(session)
    holder.set_status("running")
    try:
        with SessionStore.open(session) as reader:
            assert reader.status().status == "running"
        if command == "resume":
            assert main(["record", "--resume", str(session)]) == 2
    finally:
        holder.close()
    with SessionStore.open(session) as reader:
        assert reader.status().status == "interrupted"


def _side_files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(("-wal", "-shm",
                                                                         "-journal", ".lock")))


def test_a_finished_session_is_one_file_and_readers_add_none(small_setup, tmp_path):
    session = tmp_path / "s.labapp"
    assert main(["record", "--mock", "--config", str(small_setup(repetitions=1)),
                 "--out", str(session)]) == 0
    assert _side_files(tmp_path) == []
    with SessionStore.open(session) as store:
        assert store.count() == 6
    assert main(["info", str(session)]) == 0
    assert _side_files(tmp_path) == []


def test_a_session_left_in_wal_mode_is_read_without_side_files(tmp_path):
    """Sessions of earlier versions stayed in WAL mode; read-only media cannot take a -shm."""
    session = tmp_path / "old.labapp"
    session.write_bytes(Path("sessions/demo.labapp").read_bytes())
    conn = sqlite3.connect(session)
    assert conn.execute("PRAGMA journal_mode=WAL").fetchone() == ("wal",)
    conn.close()
    assert _side_files(tmp_path) == []
    session.chmod(0o444)
    tmp_path.chmod(0o555)
    try:
        with SessionStore.open(session) as store:
            assert store.count() == 189 and store.status().status == "completed"
    finally:
        tmp_path.chmod(0o755)
    assert _side_files(tmp_path) == []


def test_a_damaged_session_is_named_without_side_files(tmp_path):
    session = tmp_path / "bad.labapp"
    data = bytearray(Path("sessions/demo.labapp").read_bytes())
    data[18:20] = b"\x02\x02"  # in WAL mode, as earlier versions left every session
    data[4096:8192] = b"\xff" * 4096  # a page of the schema or data overwritten
    session.write_bytes(bytes(data))
    with pytest.raises(SessionError, match="damaged"):
        SessionStore.open(session).verify()
    assert _side_files(tmp_path) == []


def test_writing_a_log_into_a_finished_session_leaves_one_file(tmp_path):
    session = tmp_path / "s.labapp"
    session.write_bytes(Path("sessions/demo.labapp").read_bytes())
    with SessionStore.open(session, writable=True) as store:
        store.log("power", {"note": "test"})
    assert _side_files(tmp_path) == []
    with SessionStore.open(session) as store:
        assert store.logs("power")[-1] == {"note": "test"}


def test_a_session_in_a_folder_that_cannot_be_made_is_one_sentence(tmp_path, capsys):
    (tmp_path / "afile").write_text("")
    config = Path("sessions/paper-room.toml")
    assert main(["record", "--mock", "--config", str(config), "--out",
                 str(tmp_path / "afile" / "x.labapp")]) == 2
    assert "cannot be created: its folder" in capsys.readouterr().err


def test_a_failed_import_leaves_nothing_behind(tmp_path):
    bundle = tmp_path / "b.npz"
    assert main(["export", "sessions/demo.labapp", "--format", "npz", "--out", str(bundle)]) == 0
    with np.load(bundle) as npz:
        data = dict(npz)
    assert bool(data["simulated"]) is True  # the export of a mock session says so
    data["simulated"] = np.array(7)
    np.savez(tmp_path / "bad.npz", **data)
    assert main(["import", str(tmp_path / "bad.npz"), "--out", str(tmp_path / "s.labapp")]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.npz", "bad.npz"]


def test_a_mock_session_says_simulated_in_info_replay_json_and_csv(tmp_path, capsys):
    assert main(["info", "sessions/demo.labapp"]) == 0
    assert "SIMULATED: recorded with the mock DAQ" in capsys.readouterr().out
    out = tmp_path / "out"
    assert main(["replay", "sessions/demo.labapp", "--estimators", "maximum", "--out",
                 str(out)]) == 0
    assert "demo (SIMULATED: recorded with the mock DAQ" in capsys.readouterr().out
    assert main(["replay", "sessions/demo.labapp", "--estimators", "maximum", "--json",
                 "--out", str(out)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["recorded_with"] == {"driver": "mock", "simulated": True}
    for table in ("captures", "statistics"):
        frame = pd.read_csv(out / f"demo_{table}.csv")
        assert set(frame["simulated"]) == {True} and set(frame["recorded_with"]) == {"mock"}


def test_an_import_keeps_whether_it_was_simulated(tmp_path, capsys):
    bundle = tmp_path / "b.npz"
    assert main(["export", "sessions/demo.labapp", "--format", "npz", "--out", str(bundle)]) == 0
    assert main(["import", str(bundle), "--out", str(tmp_path / "again.labapp")]) == 0
    capsys.readouterr()
    assert main(["info", str(tmp_path / "again.labapp")]) == 0
    assert "SIMULATED: imported from a bundle" in capsys.readouterr().out
    with np.load(bundle) as npz:
        data = {k: v for k, v in npz.items() if k != "simulated"}
    np.savez(tmp_path / "unknown.npz", **data)
    assert main(["import", str(tmp_path / "unknown.npz"), "--out",
                 str(tmp_path / "unknown.labapp")]) == 0
    capsys.readouterr()
    assert main(["info", str(tmp_path / "unknown.labapp")]) == 0
    assert "origin unknown: imported from a bundle" in capsys.readouterr().out


@pytest.mark.parametrize("command", [
    ["record", "--mock", "--out", "/proc/s.labapp"],
    ["replay", "sessions/demo.labapp", "--out", "/proc/out"],
    ["export", "sessions/demo.labapp", "--format", "npz", "--out", "/proc/x.npz"],
], ids=["record", "replay", "export"])
def test_an_output_that_cannot_be_written_is_one_sentence_before_the_work(command, capsys):
    assert main(command) == 2
    err = capsys.readouterr().err
    assert err.startswith("labapp: ") and "/proc" in err and err.count("\n") == 1


def test_two_sessions_of_one_name_are_not_replayed_over_each_other(tmp_path, capsys):
    other = tmp_path / "demo.labapp"
    other.write_bytes(Path("sessions/demo.labapp").read_bytes())
    assert main(["replay", "sessions/demo.labapp", str(other), "--out", str(tmp_path)]) == 2
    assert "given twice under one name" in capsys.readouterr().err


def test_a_session_killed_while_created_says_to_record_again(tmp_path, capsys):
    (tmp_path / ".s.labapp.123.creating").write_bytes(b"")
    assert main(["info", str(tmp_path / "s.labapp")]) == 2
    assert "run the same record command again" in capsys.readouterr().err


def test_the_gui_without_a_display_is_one_sentence(monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.delenv("QT_QPA_PLATFORM", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert main(["gui", "--mock"]) == 2
    assert "the GUI cannot start: no display" in capsys.readouterr().err
