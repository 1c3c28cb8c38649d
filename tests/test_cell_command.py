"""``python -m compare.cell KIND ...``, the workers' one child command: bad arguments are one
line naming what is allowed (exit 2), and a seeds run that its plan does not hold is refused
before anything is written."""

from __future__ import annotations

from pathlib import Path

import pytest

from compare.cell import FORMS, main, seeds_argv
from mfg.runs.commandline import run_command

PLAN = """
title = "tiny"
methods = ["greedy"]
seeds = [0, 1]
[set]
num_uavs = 3
num_sensors = 6
episode_slots = 8
[budget]
train_episodes = 1
eval_episodes = 2
"""


@pytest.mark.parametrize("argv, fragment", [
    ([], "KIND is one of seeds, sweep, worker"),
    (["grid", "x"], "KIND is one of seeds, sweep, worker"),
    (["sweep"], "sweep STAGE"),
    (["sweep", "a", "b"], "sweep STAGE"),
    (["seeds", "out", "greedy"], "seeds OUT METHOD SEED"),
    (["seeds", "out", "greedy", "-1"], "seeds OUT METHOD SEED"),
])
def test_bad_arguments_are_one_line_and_exit_2(argv, fragment, capsys):
    assert run_command(main, "python -m compare.cell", argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and fragment in err


def test_a_run_the_plan_does_not_hold_is_refused_untouched(tmp_path: Path, capsys):
    (tmp_path / "plan.toml").write_text(PLAN, encoding="utf-8")
    argv = seeds_argv(tmp_path, "greedy", 2)[3:]  # the child's arguments, without python -m
    assert run_command(main, "python -m compare.cell", argv) == 2
    assert "greedy seed 2 is not a run of" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.toml"]


def test_a_sweep_stage_without_a_job_file_is_refused_untouched(tmp_path: Path, capsys):
    assert run_command(main, "python -m compare.cell", ["sweep", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "job.json" in err and "does not exist" in err
    assert list(tmp_path.iterdir()) == []


def test_a_job_step_that_is_no_python_command_is_refused(tmp_path: Path, capsys):
    (tmp_path / "job.json").write_text('{"commands": [["rm", "-rf", "{cell}"]]}')
    assert run_command(main, "python -m compare.cell", ["sweep", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "commands[0]" in err and "'-m' or '-c'" in err
    assert [p.name for p in tmp_path.iterdir()] == ["job.json"]


def test_the_sweep_argv_is_a_form_of_the_command():
    from compare.engine.steps import sweep_argv

    argv = sweep_argv(Path("stage"), python="py")
    assert argv[:3] == ["py", "-m", "compare.cell"] and argv[3] in FORMS
    assert argv[4:] == ["stage"]


def test_the_seeds_argv_is_a_form_of_the_command():
    argv = seeds_argv(Path("out"), "mfhppo", 3, python="py")
    assert argv[:3] == ["py", "-m", "compare.cell"] and argv[3] in FORMS
    assert argv[4:] == ["out", "mfhppo", "3"]
