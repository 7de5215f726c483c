"""labapp locate end to end: mock sessions with the speaker elsewhere, a multi-speaker session,
imported bundles; JSON keys, plausible errors, errors as one sentence."""

import json

import numpy as np
import pandas as pd
import pytest

from labapp.cli import main

SETUP = """
[ranging.acquisition]
front_end_band_hz = [25000.0, 45000.0]
[ranging.timing]
tau_rx_s = 0.002
[room]
size_m = [6.0, 4.27, 3.41]
absorption = 0.3
[speaker]
position_m = {speaker}
[grid]
x_m = {xs}
y_m = [2.1, 1.5]
z_m = 1.0
[session]
repetitions = 2
[mock]
noise_v = 0.002
{extra}
"""
SPEAKERS = [[3.05, 2.2, 1.0], [0.5, 0.5, 1.5], [5.5, 0.6, 1.2], [0.6, 3.7, 2.0]]
XS = [2.6, 2.0, 1.4]


def record(tmp_path, name, speaker, xs=XS, extra=""):
    config = tmp_path / f"{name}.toml"
    config.write_text(SETUP.format(speaker=speaker, xs=xs, extra=extra))
    out = tmp_path / f"{name}.labapp"
    assert main(["record", "--mock", "--config", str(config), "--out", str(out)]) == 0
    return out


def locate(capsys, *args):
    capsys.readouterr()
    assert main(["locate", *map(str, args), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def four(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("four")
    # the last session lacks one point of the grid: it is located from the other three
    return [record(tmp, f"s{k}", s, XS if k < 3 else XS[:2]) for k, s in enumerate(SPEAKERS)]


def test_four_sessions_locate_the_grid(four, tmp_path, capsys):
    data = locate(capsys, *four, "--estimators", "adaptive", "maximum", "--out", tmp_path)
    assert set(data) >= {"estimators", "sound_speed_mps"}
    assert list(data["estimators"]) == ["adaptive", "maximum"]
    for st in data["estimators"].values():
        assert {"p50", "p95", "p100", "n", "n_failed"} <= set(st)
        assert st["n"] + st["n_failed"] == 6
    adaptive = data["estimators"]["adaptive"]
    assert adaptive["n"] == 6 and adaptive["p50"] < 0.01 and adaptive["p100"] < 0.1
    assert data["sound_speed_mps"] == pytest.approx(343.99, abs=0.01)  # 20 C, 50 %: not solved
    table = pd.read_csv(tmp_path / "locate_points.csv")
    fused = table[(table["estimator"] == "adaptive") & (table["window"] == "median")]
    # the point the last session lacks: three ranges, still located
    missing = fused[(fused["x"] == 1.4)]
    assert (missing["ranges_used"] <= 3).all() and missing["horizontal_error_m"].notna().all()
    assert (table["window"].astype(str).isin(["median", "0", "1"])).all()
    for name in ("heatmaps", "cdf", "gdop"):
        assert (tmp_path / f"locate_{name}.png").stat().st_size > 10_000


def test_a_multi_speaker_session_is_located(tmp_path, capsys):
    extra = "".join(f"[[extra_speakers]]\nposition_m = {s}\n" for s in SPEAKERS[1:])
    session = record(tmp_path, "multi", SPEAKERS[0], extra=extra)
    data = locate(capsys, session, "--estimators", "adaptive", "--solve-sound-speed",
                  "--out", tmp_path / "out")
    adaptive = data["estimators"]["adaptive"]
    assert adaptive["n"] == 6 and adaptive["p50"] < 0.01
    assert data["sound_speed_mps"] == pytest.approx(343.99, abs=1.0)
    assert len(data["speakers"]) == 4


def test_imported_bundles_are_located_like_sessions(four, tmp_path, capsys):
    imported = []
    for k, s in enumerate(four):
        bundle = tmp_path / f"b{k}.npz"
        assert main(["export", str(s), "--format", "npz", "--out", str(bundle)]) == 0
        imported.append(tmp_path / f"i{k}.labapp")
        assert main(["import", str(bundle), "--out", str(imported[-1])]) == 0
    a = locate(capsys, *four, "--estimators", "adaptive", "--out", tmp_path / "a")
    b = locate(capsys, *imported, "--estimators", "adaptive", "--out", tmp_path / "b")
    # the same ranges; the crest spacing comes from the imported set-up (equal within 1 um)
    assert b["estimators"].keys() == a["estimators"].keys()
    for label, stats in a["estimators"].items():
        assert b["estimators"][label] == pytest.approx(stats, rel=1e-6, abs=1e-6)


def test_too_few_speakers_are_one_sentence(four, tmp_path, capsys):
    capsys.readouterr()
    assert main(["locate", str(four[0]), str(four[1]), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "at least 3 speaker positions: these sessions have 2" in err
    assert main(["locate", *map(str, four[:3]), "--solve-sound-speed", "--estimators",
                 "adaptive", "--out", str(tmp_path)]) == 2
    assert "--solve-sound-speed needs ranges to at least 4 speakers" in capsys.readouterr().err


def test_points_are_matched_within_a_millimetre(tmp_path, capsys):
    a = record(tmp_path, "a", SPEAKERS[0], xs=[2.6])
    b = record(tmp_path, "b", SPEAKERS[1], xs=[2.6005])  # the same points, 0.5 mm apart
    c = record(tmp_path, "c", SPEAKERS[2], xs=[2.603])  # 3 mm: other points
    capsys.readouterr()  # none of the 4 points has three ranges: said, not 4 silent failures
    assert main(["locate", str(a), str(b), str(c), "--estimators", "adaptive",
                 "--out", str(tmp_path / "o")]) == 2
    assert "grids do not match: none of their 4 points (matched within 1 mm)" in (
        capsys.readouterr().err)
    data = locate(capsys, a, b, record(tmp_path, "d", SPEAKERS[3], xs=[2.6]),
                  "--estimators", "adaptive", "--out", tmp_path / "p")
    assert data["points"] == 2 and data["estimators"]["adaptive"]["n"] == 2
    assert np.isfinite(data["estimators"]["adaptive"]["p50"])


def test_a_session_given_twice_is_one_sentence(four, tmp_path, capsys):
    capsys.readouterr()
    again = tmp_path / "again.labapp"
    again.symlink_to(four[0])
    for twice in (four[0], again):
        assert main(["locate", *map(str, four[:3]), str(twice), "--out",
                     str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"session {twice} is given twice" in err[0], err
    assert not (tmp_path / "o" / "locate_statistics.csv").exists()


def test_points_of_grids_that_match_in_part_are_said(tmp_path, capsys):
    a = record(tmp_path, "a", SPEAKERS[0], xs=[2.6, 2.0])
    b = record(tmp_path, "b", SPEAKERS[1], xs=[2.6])
    c = record(tmp_path, "c", SPEAKERS[2], xs=[2.6])
    capsys.readouterr()
    assert main(["locate", str(a), str(b), str(c), "--estimators", "adaptive", "--json",
                 "--out", str(tmp_path / "o")]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["estimators"]["adaptive"]["n_failed"] == 2
    warning = [line for line in captured.err.splitlines() if "warning" in line]
    assert len(warning) == 1 and "2 of the 4 points" in warning[0], captured.err
    assert "count as n_failed" in warning[0]


def test_an_output_folder_that_is_a_file_is_refused_before_the_replays(four, tmp_path,
                                                                         capsys):
    taken = tmp_path / "taken"
    taken.write_text("mine")
    capsys.readouterr()
    assert main(["locate", *map(str, four), "--out", str(taken)]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "is an existing file" in err and "replay" not in err
    assert taken.read_text() == "mine"
