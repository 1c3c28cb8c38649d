"""issue 23, rows 8, 11, 12 and 13: input that would give silent wrong results, fail after
long work, or end in a traceback is refused up front, one line naming the field or path and
what is allowed, exit 2, nothing written."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from compare.cli import main as compare_main
from compare.engine.cli import main as sweep_main
from compare.experiments import load_experiment
from compare.seeds.plan import load_plan
from mfg.cli import main as solve_main
from mfg.runs.config import UserInputError
from mfg.solution_file import load_solution
from mfg.system.scenario import Scenario
from rl.guide import load_guide
from rl.train_config import PPOConfig
from tests.tiny_runs import solution_copy

TINY = ["--set", "num_uavs=3", "--set", "num_sensors=5", "--set", "episode_slots=4",
        "--set", "solver.n=8", "--no-figures"]


def _files(root: Path) -> set[Path]:
    return set(root.rglob("*"))


@pytest.fixture(scope="module")
def solution(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sol") / "mfg"
    assert solve_main([*TINY, "--out", str(out)]) == 0
    return out


# row 8 ---------------------------------------------------------------------------------------
def test_a_method_listed_twice_is_refused(tmp_path):
    plan = tmp_path / "plan.toml"
    plan.write_text('title = "x"\nmethods = ["greedy", "rstd", "greedy"]\nseeds = [0, 1]\n')
    with pytest.raises(UserInputError, match="'greedy' twice"):
        load_plan(plan)
    exp = tmp_path / "exp.toml"
    exp.write_text('title = "t"\nfigure = "aoi_vs"\nx = "num_uavs"\nmethods = ["greedy",'
                   ' "greedy"]\nseeds = [0]\n[grid]\nnum_uavs = [2]\n')
    with pytest.raises(UserInputError, match="'greedy' twice"):
        load_experiment(exp)


def test_a_learner_key_no_method_of_the_plan_reads_is_refused(tmp_path, capsys):
    plan = tmp_path / "plan.toml"
    plan.write_text('title = "x"\nmethods = ["greedy", "mfhppo"]\nseeds = [0, 1]\n'
                    '[set]\n"madqn.lr" = "abc"\n')
    assert compare_main(["seeds", str(plan), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "'madqn.lr'" in err and str(plan) in err and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()


def test_a_methods_subset_keeps_a_readable_plan(tmp_path, capsys):
    """--methods greedy of a plan with ppo.* keys: its plan.toml still reads (claims)."""
    plan = tmp_path / "plan.toml"
    plan.write_text('title = "x"\nmethods = ["greedy", "mfhppo"]\nseeds = [0, 1]\n'
                    '[set]\nnum_uavs = 2\nnum_sensors = 4\nepisode_slots = 4\n'
                    '"ppo.clip" = 0.3\n[budget]\neval_episodes = 2\n')
    out = tmp_path / "out"
    assert compare_main(["seeds", str(plan), "--out", str(out), "--methods", "greedy"]) == 0
    capsys.readouterr()
    assert compare_main(["claims", str(out)]) == 0, capsys.readouterr().err


def test_a_complex_density_is_refused(solution, tmp_path):
    with np.load(solution / "solution.npz") as d:
        m = d["m"] + 1e-3j
    with pytest.raises(UserInputError, match="array m has dtype complex"):
        load_solution(solution_copy(solution, tmp_path, m=m))


@pytest.mark.parametrize("value", ["nan", "inf", "-1", "0"])
def test_cpus_per_cell_must_be_a_positive_number(tmp_path, capsys, value):
    # In process: a child ``python -m compare.engine`` spent 4 s importing to refuse in
    # milliseconds (tests/test_sweep.py runs the command itself for its exit code).
    exp = tmp_path / "exp.toml"
    exp.write_text('title = "t"\nfigure = "aoi_vs"\nx = "num_uavs"\nmethods = ["greedy"]\n'
                   'seeds = [0]\n[grid]\nnum_uavs = [2]\n')
    assert sweep_main([str(exp), "--out", str(tmp_path / "out"), "--cpus-per-cell", value]) == 2
    err = capsys.readouterr().err
    assert "--cpus-per-cell" in err and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()


# row 12 --------------------------------------------------------------------------------------
@pytest.mark.parametrize("u", ["text", "object"])
def test_a_guide_value_that_is_not_numbers_is_one_line(solution, tmp_path, u):
    with np.load(solution / "solution.npz") as d:
        shape = d["u"].shape
    bad = np.full(shape, "x") if u == "text" else np.array([{"a": 1}], dtype=object)
    copy = solution_copy(solution, tmp_path, u=bad)
    scenario = Scenario(num_uavs=3, num_sensors=5, episode_slots=4)
    with pytest.raises(UserInputError, match="u"):
        load_guide(PPOConfig(guide="kl", guide_solution=str(copy)), scenario)


def test_a_negative_zero_is_zero(tmp_path, capsys):
    """``--set initial_aoi_max=-0.0`` passed the range check and then failed in numpy."""
    from rl.cli import main as train_main

    out = tmp_path / "o"
    code = train_main(["--algo", "greedy", "--set", "num_uavs=2", "--set", "num_sensors=4",
                       "--set", "episode_slots=4", "--set", "initial_aoi_max=-0.0",
                       "--eval-episodes", "2", "--no-progress", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 0 and "Traceback" not in err, err
    assert "initial_aoi_max = 0.0" in (out / "config.toml").read_text()
