"""mfaoi-compare end to end on a tiny solved scenario, and its bad-input handling."""

import json

import numpy as np
import pytest

from compare.cli import main as compare_main
from mfg.cli import main as solve_main

TINY = ["--set", "num_uavs=4", "--set", "num_sensors=6", "--set", "episode_slots=6",
        "--set", "solver.n=8"]


@pytest.fixture(scope="module")
def solution(tmp_path_factory):
    out = tmp_path_factory.mktemp("sol") / "mfg"
    assert solve_main([*TINY, "--out", str(out), "--no-figures"]) == 0
    return out


def test_evaluate_mfg_writes_an_evaluation_folder(solution, tmp_path):
    out = tmp_path / "eval"
    assert compare_main(["evaluate-mfg", "--solution", str(solution), "--eval-episodes", "8",
                         "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["algo"] == "mfg" and summary["episodes"] == 8
    assert summary["avg_aoi_mean"] > 0 and (out / "episodes.csv").is_file()
    again = tmp_path / "again"
    compare_main(["evaluate-mfg", "--solution", str(solution), "--eval-episodes", "8",
                  "--out", str(again)])
    assert (again / "episodes.csv").read_text() == (out / "episodes.csv").read_text()


def test_density_comparison_reports_distances_and_a_verdict(solution, tmp_path, capsys):
    out = tmp_path / "dens"
    assert compare_main(["density", "--solution", str(solution), "--eval-episodes", "20",
                         "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["w1_m"]) == 7 and summary["w1_mean_m"] >= 0
    assert summary["verdict"] in capsys.readouterr().out
    with np.load(out / "density.npz") as d:
        assert d["sim"].shape == d["pde"].shape == (7, 8, 8)
        np.testing.assert_allclose(d["sim"].sum(axis=(1, 2)) * (1000 / 8) ** 2, 1.0)
    for png in ("density_heatmaps.png", "density_distance.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"


TINY_LEARNER = ["--set", "ppo.hidden=16", "--set", "ppo.lstm_hidden=8", "--set", "ppo.num_envs=2",
                "--set", "ppo.seq_len=3", "--set", "ppo.num_minibatches=2", "--set", "ppo.epochs=1",
                "--train-episodes", "4", "--eval-episodes", "2", "--no-progress"]


def test_density_of_a_trained_learner_folder(solution, tmp_path, capsys):
    """--policy RUN_DIR: the learner a train-rl folder holds, against the PDE (issue 24)."""
    from rl.cli import main as train_main

    run = tmp_path / "learner"
    assert train_main(["--algo", "mfhppo", *TINY[:6], *TINY_LEARNER, "--out", str(run)]) == 0
    out = tmp_path / "dens"
    assert compare_main(["density", "--solution", str(solution), "--policy", str(run),
                         "--eval-episodes", "6", "--out", str(out), "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["policy"] == "mfhppo" and summary["policy_arg"] == str(run)
    assert summary["verdict"].startswith("mfhppo ")
    assert summary["verdict"] in capsys.readouterr().out
    with np.load(out / "density.npz") as d:
        np.testing.assert_allclose(d["sim"].sum(axis=(1, 2)) * (1000 / 8) ** 2, 1.0)
    # a learner trained on another scenario is refused, naming the setting; nothing written
    other = tmp_path / "other"
    assert train_main(["--algo", "mfhppo", "--set", "num_uavs=3", *TINY[2:6], *TINY_LEARNER,
                       "--out", str(other)]) == 0
    capsys.readouterr()
    assert compare_main(["density", "--solution", str(solution), "--policy", str(other),
                         "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "trained with num_uavs = 3" in err and "num_uavs = 4" in err and err.count("\n") == 1
    assert compare_main(["density", "--solution", str(solution), "--policy", "nonsense",
                         "--out", str(tmp_path / "x")]) == 2
    assert "neither mfg, a heuristic" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("args, fragment", [
    (["--set", "num_sensors=7"], "--set num_sensors = 7 changes the model the solution was"
                                 " solved for (num_sensors = 6 in"),
    (["--seed", "5"], "sensors differ"),
    (["--set", "episode_slots=9"], "--set episode_slots = 9 changes the model"),
    (["--eval-episodes", "1"], "--eval-episodes = 1 is out of range: allowed [2, inf]"),
])
def test_mismatches_exit_2_naming_both_sides(solution, tmp_path, capsys, args, fragment):
    assert compare_main(["evaluate-mfg", "--solution", str(solution), "--out",
                         str(tmp_path / "x"), *args]) == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1
    assert not (tmp_path / "x").exists()


def test_missing_and_corrupt_solutions(tmp_path, capsys):
    assert compare_main(["density", "--solution", str(tmp_path / "none"), "--out",
                         str(tmp_path / "x")]) == 2
    assert "does not exist" in capsys.readouterr().err
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "solution.npz").write_bytes(b"garbage")
    assert compare_main(["evaluate-mfg", "--solution", str(bad), "--out",
                         str(tmp_path / "y")]) == 2
    assert "not a solve-mfg .npz archive" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad"]
