"""train-rl for the learners: the results folder, resuming a killed or interrupted run to
exactly the uninterrupted run's metrics, and bad input (exit 2, one line, nothing written)."""

import csv
import json
import signal
import subprocess
import sys
import time

import pytest
from tiny_runs import interrupted_at

from rl.cli import main
from rl.learned import load_policy
from rl.train_run import work_dir

TINY = ["--set", "num_uavs=2", "--set", "num_sensors=4", "--set", "episode_slots=8",
        "--set", "area=300", "--eval-episodes", "6", "--no-progress"]
TINY_PPO = [*TINY, "--set", "ppo.hidden=16", "--set", "ppo.lstm_hidden=8",
            "--set", "ppo.num_envs=2", "--set", "ppo.seq_len=4", "--set", "ppo.num_minibatches=2",
            "--set", "ppo.epochs=2"]
TIMING = ("agent_steps_per_s", "seconds")


def _metrics(folder):
    rows = list(csv.DictReader((folder / "metrics.csv").read_text().splitlines()))
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


@pytest.mark.parametrize("algo, extra", [
    ("mfhppo", TINY_PPO), ("mfhppo-nolstm", TINY_PPO), ("ppo", TINY_PPO),
    ("madqn", [*TINY, "--set", "madqn.hidden=16", "--set", "madqn.num_envs=2",
               "--set", "madqn.learning_starts=8", "--set", "madqn.batch_size=8"]),
])
def test_learner_run_writes_a_complete_folder_and_loads_back(tmp_path, capsys, algo, extra):
    out = tmp_path / "run"
    assert main(["--algo", algo, "--out", str(out), "--train-episodes", "8", "--seed", "2",
                 *extra]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"config.toml", "seed.txt", "versions.json", "run.json", "metrics.csv",
            "checkpoint.pt", "policy.pt", "episodes.csv", "summary.json", "aoi_over_time.png",
            "learning_curve.png"} <= names
    assert not work_dir(out).exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["training_episodes"] == 8 and summary["episodes"] == 6
    assert summary["avg_aoi_ci95"] > 0
    rows = _metrics(out)
    assert [int(r["episode"]) for r in rows] == [2, 4, 6, 8]
    assert {"avg_aoi", "return"} <= set(rows[0])
    if algo != "madqn":
        assert {"pg_loss", "v_loss", "entropy", "approx_kl", "clip_fraction"} <= set(rows[0])
    # The folder's policy evaluates to the summary's number (same seed, same episodes).
    from rl.evaluate import evaluate
    policy, scenario = load_policy(out)
    assert scenario.num_uavs == 2 and scenario.seed == 2
    res = evaluate(policy, scenario, 6, scenario.seed)
    assert res.mean == pytest.approx(summary["avg_aoi_mean"], rel=1e-12)
    # The resolved config reproduces the run.
    again = tmp_path / "again"
    assert main(["--algo", algo, "--out", str(again), "--config", str(out / "config.toml"),
                 "--train-episodes", "8", "--eval-episodes", "6", "--no-progress"]) == 0
    assert _metrics(again) == rows
    assert "average AoI" in capsys.readouterr().out


# 20 iterations of 2 episodes, a periodic checkpoint every 5 of them: enough to interrupt between
# checkpoints and to resume across later ones (a longer run proved nothing more and took 3x).
RESUMABLE = ["--algo", "mfhppo", "--train-episodes", "40", "--checkpoint-every", "10", *TINY_PPO]


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    """The uninterrupted run the interrupted ones must reproduce."""
    out = tmp_path_factory.mktemp("full") / "full"
    assert main([*RESUMABLE, "--out", str(out)]) == 0
    return out


def _same_results(a, b):
    assert _metrics(a) == _metrics(b)
    sa = json.loads((a / "summary.json").read_text())
    sb = json.loads((b / "summary.json").read_text())
    assert sa["avg_aoi_mean"] == sb["avg_aoi_mean"] and sa["training_episodes"] == 40
    assert (a / "episodes.csv").read_text() == (b / "episodes.csv").read_text()


def test_killed_run_resumes_to_the_uninterrupted_metrics(tmp_path, full_run):
    """SIGKILL (no chance to clean up) once the first periodic checkpoint exists."""
    part = subprocess.Popen([sys.executable, "-m", "rl.cli", *RESUMABLE, "--out", "part"],
                            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ckpt = work_dir(tmp_path / "part") / "checkpoint.pt"
    deadline = time.monotonic() + 240
    while not ckpt.exists() and time.monotonic() < deadline and part.poll() is None:
        time.sleep(0.005)
    part.kill()
    assert part.wait(timeout=60) == -signal.SIGKILL
    assert not (tmp_path / "part").exists()  # an unfinished run is no results folder
    assert 0 < len(_metrics(work_dir(tmp_path / "part"))) < 20
    # The kill is what needs a child process; the resume runs in this one (no second start-up).
    assert main(["--algo", "mfhppo", "--out", str(tmp_path / "part"), "--resume",
                 "--no-progress"]) == 0
    _same_results(tmp_path / "part", full_run)


def test_ctrl_c_checkpoints_and_resumes_to_the_uninterrupted_metrics(tmp_path, full_run,
                                                                    monkeypatch, capsys):
    """Ctrl-C (SIGINT) between checkpoints: the current iteration ends, a checkpoint is
    written, exit code 130; --resume then continues from exactly there."""
    import rl.train_run

    # episode 14: not a periodic checkpoint (every 10)
    monkeypatch.setattr(rl.train_run, "train", interrupted_at(14))
    out = tmp_path / "part"
    assert main([*RESUMABLE, "--out", str(out)]) == 130
    assert "checkpoint at episode 14" in capsys.readouterr().err
    assert len(_metrics(work_dir(out))) == 7 and not out.exists()
    monkeypatch.undo()
    assert main(["--algo", "mfhppo", "--out", str(out), "--resume", "--no-progress"]) == 0
    _same_results(out, full_run)


def test_a_resume_that_extends_the_run_is_recorded(tmp_path, monkeypatch, capsys):
    """--resume --train-episodes N trains to N; the finished folder says so: run.json's
    episodes, and the resume's command line beside the first one in command.json."""
    import rl.train_run

    monkeypatch.setattr(rl.train_run, "train", interrupted_at(14))
    out = tmp_path / "part"
    assert main([*RESUMABLE, "--out", str(out)]) == 130
    first = json.loads((work_dir(out) / "command.json").read_text())["argv"]
    monkeypatch.undo()
    monkeypatch.setattr(sys, "argv", ["train-rl", "--resume", "--train-episodes", "44"])
    assert main(["--algo", "mfhppo", "--out", str(out), "--resume", "--train-episodes", "44",
                 "--no-progress"]) == 0
    assert json.loads((out / "run.json").read_text())["episodes"] == 44
    assert json.loads((out / "summary.json").read_text())["training_episodes"] == 44
    command = json.loads((out / "command.json").read_text())
    assert command["argv"] == first
    assert command["resumed"] == [["train-rl", "--resume", "--train-episodes", "44"]]


def test_an_interrupt_in_the_final_evaluation_says_how_to_finish(tmp_path, monkeypatch,
                                                                 capsys):
    """Ctrl-C after the training, in the evaluation: exit 130, a line saying the training is
    done and where its checkpoint is, and --resume finishes the run."""
    import rl.run_api

    def interrupted(*a, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(rl.run_api, "evaluate", interrupted)
    out = tmp_path / "part"
    assert main([*RESUMABLE, "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert "trained 40 episodes (checkpoint in" in err and "continue with --resume" in err
    monkeypatch.undo()
    assert main(["--algo", "mfhppo", "--out", str(out), "--resume", "--no-progress"]) == 0
    assert (out / "summary.json").is_file()


def test_a_resume_below_the_episodes_trained_ends_there_and_says_so(tmp_path, monkeypatch,
                                                                     capsys):
    """--resume --train-episodes N below what the checkpoint holds ends the run with what it
    has trained (a run started too long is ended so), says so in one line and records the
    episodes it has."""
    import rl.train_run

    monkeypatch.setattr(rl.train_run, "train", interrupted_at(14))
    out = tmp_path / "part"
    assert main([*RESUMABLE, "--out", str(out)]) == 130
    monkeypatch.undo()
    capsys.readouterr()
    assert main(["--algo", "mfhppo", "--out", str(out), "--resume", "--train-episodes", "10",
                 "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "has trained 14 episodes, more than --train-episodes 10: it ends there" in err
    assert json.loads((out / "run.json").read_text())["episodes"] == 14
    assert json.loads((out / "summary.json").read_text())["training_episodes"] == 14


@pytest.mark.parametrize("args, fragment", [
    (["--algo", "mfhppo", "--set", "ppo.clip=0"], "ppo.clip = 0.0 is out of range"),
    (["--algo", "mfhppo", "--set", "ppo.seq_len=7"], "seq_len = 7 must divide episode_slots"),
    (["--algo", "mfhppo", "--set", "ppo.use_lstm=false"], "contradicts --algo mfhppo"),
    (["--algo", "ppo", "--set", "ppo.entropy_mode=max"], "ppo.entropy_mode = 'max' is not"),
    (["--algo", "mfhppo", "--set", "ppo.nonsense=1"], "unknown config key 'ppo.nonsense'"),
    (["--algo", "mfhppo", "--set", "madqn.lr=0.1"], "[madqn] settings do not apply"),
    (["--algo", "madqn", "--set", "madqn.lr=0"], "madqn.lr = 0.0 is out of range"),
    (["--algo", "madqn", "--preset", "paper"], "applies to the PPO learners only"),
    (["--algo", "mfhppo", "--train-episodes", "0"], "--train-episodes = 0 is out of range"),
    (["--algo", "mfhppo", "--eval-episodes", "1"], "--eval-episodes = 1 is out of range"),
    (["--algo", "mfhppo", "--resume"], "no interrupted run to resume"),
    (["--algo", "mfhppo", "--config", "nope.toml"], "does not exist"),
])
def test_bad_input_exits_2_one_line_nothing_written(tmp_path, capsys, args, fragment):
    out = tmp_path / "never"
    assert main([*args, "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1, err
    assert list(tmp_path.iterdir()) == []


def test_existing_runs_are_not_overwritten(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    assert main(["--algo", "mfhppo", "--out", str(out), "--train-episodes", "2", *TINY_PPO]) == 2
    assert "already exists" in capsys.readouterr().err
    assert main(["--algo", "mfhppo", "--out", str(out), "--resume", "--no-progress"]) == 2
    assert "finished run" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "precious"
    # An interrupted run is kept until resumed or overwritten explicitly.
    other = tmp_path / "other"
    work_dir(other).mkdir()
    (work_dir(other) / "checkpoint.pt").write_bytes(b"partial")
    assert main(["--algo", "mfhppo", "--out", str(other), "--train-episodes", "2", *TINY_PPO]) == 2
    assert "--resume" in capsys.readouterr().err
    assert (work_dir(other) / "checkpoint.pt").read_bytes() == b"partial"


def test_a_replay_learner_that_would_never_learn_is_warned_of(tmp_path, capsys):
    """MADQN waits for madqn.learning_starts stored slots: a budget that stores fewer is said
    before training (it would end as its untrained network); one that learns says nothing."""
    dqn = ["--algo", "madqn", *TINY, "--set", "madqn.hidden=16", "--set", "madqn.num_envs=2"]
    assert main([*dqn, "--train-episodes", "2", "--out", str(tmp_path / "never")]) == 0
    err = capsys.readouterr().err
    assert "madqn stores 16 slots in 2 episodes, fewer than the 1000" in err
    assert main([*dqn, "--train-episodes", "2", "--set", "madqn.learning_starts=0", "--set",
                 "madqn.batch_size=8", "--out", str(tmp_path / "learns")]) == 0
    assert "warning" not in capsys.readouterr().err
