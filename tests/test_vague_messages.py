"""Messages that name what is wrong (issue 36, row 13): a write refused by a file-size limit
names the folder being written, a deleted working folder is said, sensors that differ in
place (not in number) say where, and a plan without a title says that it is missing."""

from __future__ import annotations

import os
import resource
import subprocess
import sys

import pytest

from compare.cli import main as compare_main
from mfg.runs.config import UserInputError
from mfg.solution_file import check_matches
from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from tests.test_solution_file import synthetic
from tests.tiny_runs import SMALL, greedy_run, one_line_error


def test_a_file_size_limit_names_the_folder_being_written(tmp_path):
    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (8000, 8000))  # the PNG is larger

    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-c", "import sys; from rl.entry import train_rl;"
                           " sys.exit(train_rl())", "--algo", "greedy", *SMALL,
                           "--eval-episodes", "2", "--no-progress", "--out", str(out)],
                          capture_output=True, text=True, timeout=120, preexec_fn=limit)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "ulimit -f" in done.stderr
    assert f"cannot use {str(out)!r}: File too large" in done.stderr, done.stderr
    assert not out.exists()


def test_a_deleted_working_folder_is_said(tmp_path, monkeypatch, capsys):
    gone = tmp_path / "gone"
    gone.mkdir()
    monkeypatch.chdir(gone)
    gone.rmdir()
    assert greedy_run(tmp_path / "run") == 2
    one_line_error(capsys, "the working folder no longer exists")
    assert not (tmp_path / "run").exists()


def test_sensors_in_other_places_say_where():
    sc = Scenario(num_uavs=5, num_sensors=7, episode_slots=6, sigma=0.0)
    with pytest.raises(UserInputError) as err:
        check_matches(synthetic(sc=sc), SwarmCore(Scenario(num_uavs=5, num_sensors=7,
                                                           episode_slots=6, seed=1), 1))
    text = str(err.value)
    assert "sensors differ: 7 of the 7 sensors lie elsewhere; sensor 0 is at (" in text, text
    assert "7 sensors, the scenario 7" not in text


def test_a_plan_without_a_title_says_it_is_missing(tmp_path, capsys):
    plan = tmp_path / "plan.toml"
    plan.write_text('methods = ["rstd"]\nseeds = [0, 1]\n', encoding="utf-8")
    assert compare_main(["seeds", str(plan), "--out", str(tmp_path / "x")]) == 2
    one_line_error(capsys, "title is missing")
    assert os.listdir(tmp_path) == ["plan.toml"]
