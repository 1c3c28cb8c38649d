"""train-rl for heuristics: results folder; bad input exits 2, one line, nothing written."""

import csv
import json
import subprocess
import sys
import tomllib

import pytest

from rl.cli import main

FAST = ["--set", "num_uavs=3", "--set", "num_sensors=8", "--set", "episode_slots=10",
        "--eval-episodes", "6", "--no-progress"]


def test_heuristic_run_writes_a_complete_results_folder(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["--algo", "namas", "--out", str(out), "--seed", "4", *FAST,
                 "--set", "heuristics.namas_radius=150"]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"config.toml", "seed.txt", "versions.json", "episodes.csv", "summary.json",
            "aoi_over_time.png"} <= names
    cfg = tomllib.loads((out / "config.toml").read_text())
    assert cfg["num_uavs"] == 3 and cfg["seed"] == 4 and cfg["heuristics"]["namas_radius"] == 150
    assert (out / "seed.txt").read_text().strip() == "4"
    summary = json.loads((out / "summary.json").read_text())
    rows = list(csv.DictReader((out / "episodes.csv").read_text().splitlines()))
    assert len(rows) == 6 == summary["episodes"]
    mean = sum(float(r["avg_aoi"]) for r in rows) / 6
    assert summary["avg_aoi_mean"] == pytest.approx(mean, rel=1e-5)
    assert summary["avg_aoi_ci95"] > 0
    assert (out / "aoi_over_time.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "average AoI" in capsys.readouterr().out


def test_the_resolved_config_reproduces_the_run(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["--algo", "rstd", "--out", str(a), *FAST, "--set", "seed=9"]) == 0
    assert main(["--algo", "rstd", "--out", str(b), "--config", str(a / "config.toml"),
                 "--eval-episodes", "6", "--no-progress"]) == 0
    assert (a / "episodes.csv").read_text() == (b / "episodes.csv").read_text()


@pytest.mark.parametrize("args, fragment", [
    (["--set", "num_uavs=0"], "num_uavs = 0 is out of range: allowed [1, 100000]"),
    (["--set", "layout=hex"], "layout = 'hex' is not allowed"),
    (["--set", "heuristics.namas_radius=-1"], "heuristics.namas_radius = -1.0 is out of range"),
    (["--set", "nonsense=3"], "unknown config key 'nonsense'"),
    (["--set", "ppo.clip=0.3"], "[ppo] settings apply to the learners (mfhppo,"),
    (["--set", "madqn.lr=0.01"], "[madqn] settings apply to the learners (madqn), not to"),
    (["--set", "ppo.nonsense=1"], "unknown config key 'ppo.nonsense'"),
    (["--eval-episodes", "1"], "--eval-episodes = 1 is out of range: allowed [2, inf]"),
    (["--train-episodes", "10"], "--train-episodes: greedy is a heuristic and does not train"),
    (["--preset", "announce"], "--preset: greedy is a heuristic and does not train"),
    (["--resume"], "--resume: greedy is a heuristic"),
    (["--checkpoint-every", "5"], "--checkpoint-every: greedy is a heuristic"),
    (["--config", "missing.toml"], "does not exist"),
    (["--set", "layout=file", "--set", "layout_file=nope.csv"], "layout_file 'nope.csv' does"),
])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, args, fragment):
    out = tmp_path / "never"
    assert main(["--algo", "greedy", "--out", str(out), "--no-progress", *args]) == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


def test_broken_sensor_file_and_unknown_algo_from_the_real_command(tmp_path):
    bad = tmp_path / "s.csv"
    bad.write_text("x,y\n1,2\n5000,3\n")
    proc = subprocess.run(
        [sys.executable, "-m", "rl.cli", "--algo", "rstd", "--out", str(tmp_path / "o"),
         "--set", "layout=file", "--set", f"layout_file={bad}", "--set", "num_sensors=2"],
        capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "outside the area" in proc.stderr and proc.stderr.count("\n") == 1
    proc = subprocess.run([sys.executable, "-m", "rl.cli", "--algo", "teleport", "--out", "o"],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.csv"]


def test_existing_out_is_not_overwritten(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    assert main(["--algo", "rstd", "--out", str(out), *FAST]) == 2
    assert "already exists" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "precious"
    # --overwrite replaces only a folder this tool wrote (issue 11): this one is the user's.
    assert main(["--algo", "rstd", "--out", str(out), *FAST, "--overwrite"]) == 2
    assert "not written by this tool" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "precious"
    ours = tmp_path / "ours"
    assert main(["--algo", "rstd", "--out", str(ours), *FAST]) == 0
    (ours / "stale.txt").write_text("old")
    assert main(["--algo", "rstd", "--out", str(ours), *FAST, "--overwrite"]) == 0
    assert not (ours / "stale.txt").exists() and (ours / "summary.json").exists()


def test_a_resumed_run_keeps_its_preset_label(tmp_path):
    """--preset is refused on --resume, so the label of a resumed run comes from its run.json
    (a resumed `--preset announce` run was labelled `default` in its results)."""
    from mfg.runs.config import dumps_toml, to_mapping
    from mfg.runs.results import write_json
    from rl.train_run import TrainOptions, resolve_configs, resolve_resumed, work_dir
    from rl.training import CHECKPOINT

    out = tmp_path / "run"
    work = work_dir(out)
    work.mkdir()
    scenario, cfg = resolve_configs("mfhppo", "announce", None, ["num_uavs=3", "num_sensors=6"])
    (work / "config.toml").write_text(
        dumps_toml({**to_mapping(scenario), "ppo": to_mapping(cfg)}), encoding="utf-8")
    write_json(work / "run.json", {"algo": "mfhppo", "preset": "announce", "episodes": 8,
                                   "eval_episodes": 4})
    (work / CHECKPOINT).write_bytes(b"")  # only its presence is checked when resolving
    run = resolve_resumed(TrainOptions("mfhppo", out), out, work)
    assert run.preset == "announce" and run.resume and run.cfg == cfg


def test_a_run_without_tensorboard_says_so_in_one_line(tmp_path, monkeypatch, capsys):
    """The quick start's install has no TensorBoard: the skip is said, not silent."""
    import importlib.util

    from rl import training

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "tensorboard" else real(name, *a))
    assert training._tensorboard(tmp_path) is None
    assert capsys.readouterr().err == training.TENSORBOARD_MISSING + "\n"
    assert training._tensorboard(tmp_path, announce=False) is None  # --no-progress: quiet
    assert capsys.readouterr().err == ""
    assert not (tmp_path / "tensorboard").exists()
