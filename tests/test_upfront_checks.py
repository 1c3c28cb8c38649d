"""issue 23, row 11: what can fail after long work is checked before it: the final name's
length, ``..`` through a folder that does not exist, the seeds' range, the evaluation's
memory (one line, exit 2, nothing written)."""

from __future__ import annotations

from pathlib import Path

import pytest
from tiny_runs import SMALL, greedy_run, one_line_error

from compare.cli import main as compare_main
from rl.cli import main as train_main

PPO = ["--set", "ppo.hidden=8", "--set", "ppo.lstm_hidden=4", "--set", "ppo.num_envs=2",
       "--set", "ppo.num_minibatches=1"]




# row 11 --------------------------------------------------------------------------------------
def test_an_out_name_too_long_for_the_staging_names_is_refused_up_front(tmp_path, capsys):
    out = tmp_path / ("x" * 244)
    code = train_main(["--algo", "ppo", *SMALL, *PPO, "--train-episodes", "2", "--eval-episodes",
                       "2", "--no-progress", "--out", str(out)])
    assert code == 2
    one_line_error(capsys, "--out", "too long")
    assert list(tmp_path.iterdir()) == []


def test_dotdot_through_a_folder_that_does_not_exist_is_refused(tmp_path, monkeypatch,
                                                               capsys):
    monkeypatch.chdir(tmp_path)
    assert greedy_run(Path("newdir/../newdir")) == 2
    one_line_error(capsys, "'newdir'", "does not exist")
    assert list(tmp_path.iterdir()) == []


def test_seeds_out_of_range_are_refused_before_anything_is_written(tmp_path, capsys):
    plan = tmp_path / "plan.toml"
    plan.write_text(f'title = "x"\nmethods = ["greedy"]\nseeds = [0, {2**63}]\n'
                    '[set]\nnum_uavs = 2\nnum_sensors = 4\nepisode_slots = 4\n'
                    '[budget]\neval_episodes = 2\n')
    assert compare_main(["seeds", str(plan), "--out", str(tmp_path / "out")]) == 2
    one_line_error(capsys, "seed", "out of range")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("algo", ["greedy", "ppo"])
def test_an_evaluation_too_big_for_memory_is_refused(tmp_path, capsys, algo):
    code = train_main(["--algo", algo, *SMALL, *(PPO if algo == "ppo" else []),
                       *(["--train-episodes", "2"] if algo == "ppo" else []),
                       "--eval-episodes", "1000000000000", "--no-progress",
                       "--out", str(tmp_path / "o")])
    assert code == 2
    one_line_error(capsys, "memory")
    assert list(tmp_path.iterdir()) == []
