"""Sizes the ranges allow but memory cannot hold are refused before anything is allocated,
with the estimate; a slow grid is announced (issue 11, row 5)."""

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from mfg.cli import main as solve_main
from mfg.runs.config import UserInputError
from mfg.solver_config import SolverConfig
from mfg.system.scenario import Scenario
from rl.cli import main as train_main
from rl.dqn_config import DQNConfig
from rl.memory import check_evaluation_memory, check_training_memory
from rl.methods import learner
from rl.train_config import PRESETS, PPOConfig

HUGE = ["--set", "num_uavs=100000", "--set", "num_sensors=100000"]


@pytest.mark.parametrize("args", [
    ["--algo", "mfhppo", "--set", "ppo.hidden=65536"],
    ["--algo", "madqn", "--set", "madqn.hidden=65536"],
    ["--algo", "mfhppo", *HUGE],
    ["--algo", "madqn", *HUGE],
    ["--algo", "greedy", *HUGE],
    ["--algo", "rstd", *HUGE],
])
def test_train_rl_refuses_what_cannot_fit(tmp_path, capsys, args):
    assert train_main([*args, "--no-progress", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "GiB of memory, more than this machine's" in err and err.count("\n") == 1, err
    assert list(tmp_path.iterdir()) == []


def test_solve_mfg_refuses_what_cannot_fit(tmp_path, capsys):
    # one by one (the class form would hold 256 classes, not 100,000 sensors)
    assert solve_main(["--set", "solver.n=512", "--set", "num_sensors=100000",
                       "--set", "solver.sensor_form=sensors", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "solver.n = 512" in err and "GiB of memory" in err and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


def test_a_slow_grid_is_announced_before_the_work(tmp_path):
    """solver.n = 512 is allowed: it starts with a warning of the time per iteration."""
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    # 5 sensors (the estimate counts at least 100) and no JIT: the same warning, but the set-up
    # before it (the sensors' link matrices on 512 x 512 cells) takes 3 s of CPU instead of 11.
    proc = subprocess.Popen([sys.executable, "-m", "mfg.cli", "--set", "solver.n=512",
                             "--set", "num_sensors=5", "--set", "solver.jit=false",
                             "--out", "x"], cwd=tmp_path, env=env, text=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        line = proc.stderr.readline()
        proc.send_signal(signal.SIGTERM)
        proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert "warning: solver.n = 512 with 8 x 8 assignment blocks is slow: about" in line
    assert "per outer iteration" in line and "solver.assignment_n" in line
    assert proc.returncode == 130
    assert list(tmp_path.iterdir()) == []


def test_the_time_estimate_weighs_the_assignment_blocks():
    """On a 1,000 km field the automatic grid takes 128 x 128 assignment blocks, whose slot
    programs took 195 s an outer iteration (measured with solver.n = 128); the estimate says
    minutes there, not the grid's 1.4 s, and stays under a second at the default."""
    from mfg.nash import resolve_grid
    from mfg.solve_run import solve_estimate

    def seconds(scenario, **solver):
        return solve_estimate(scenario, resolve_grid(scenario, SolverConfig(**solver)))[1]

    assert seconds(Scenario()) < 1.0
    assert 100.0 < seconds(Scenario(area=1e6), n=128, assignment_n=128) < 400.0
    assert seconds(Scenario(area=1e6)) > 100.0  # the automatic n = 512, 128 x 128 blocks
    assert seconds(Scenario(area=1e6), n=128, assignment_n=16) < 10.0
    # 2,000 slots at n = 16 took ~50 s an iteration (the grid's part alone says 0.8 s)
    assert 20.0 < seconds(Scenario(episode_slots=2000), n=16) < 100.0


def test_the_evaluation_estimate_is_refused_with_its_size():
    big = Scenario(num_uavs=100000, num_sensors=100000)
    with pytest.raises(UserInputError, match=r"evaluate-mfg \(I = 100000, J = 100000, 100"
                                             r" episodes, 64 at once\) needs about [0-9,.]+"
                                             r" GiB"):
        check_evaluation_memory(big, 100, "evaluate-mfg")
    check_evaluation_memory(Scenario(), 100, "evaluate-mfg")  # the default fits


def test_the_defaults_and_the_paper_preset_fit_easily():
    sc = Scenario()
    for cfg in (PPOConfig(), PPOConfig(**{k: v for k, v in PRESETS["paper"].items()}),
                DQNConfig()):
        algo = "madqn" if isinstance(cfg, DQNConfig) else "mfhppo"
        assert learner(algo).memory_bytes(sc, cfg) < 2 * 2**30
        check_training_memory(learner(algo), sc, cfg)


PEAK_GIB_REGION = 6.36  # 6.83 GB, the region's solve under /usr/bin/time -v (load 1.2-4.3)


def test_the_solve_estimate_holds_the_class_forms_age_states():
    """At the 31.6 km region (I = 20,000, J = 100,000, the class form on 239 x 239 cells)
    the age model's state of every PDE step, 1.7 GB per copy, is most of a solve's memory:
    the estimate counts two copies (the last and the current Nash evaluation's), above the
    peak measured there (``/usr/bin/time -v solve-mfg``, docs/performance.md, "(i)") and
    within the 8 GB the region is to fit in."""
    from mfg.nash import resolve_grid, time_step
    from mfg.polling_models import matching_state_floats
    from mfg.solve_run import AGE_STATE_COPIES, solve_estimate
    from mfg.solver_config import SolverConfig

    region = Scenario(num_uavs=20000, num_sensors=100000, area=31623.0)
    cfg = resolve_grid(region, SolverConfig())
    steps = region.episode_slots * time_step(region, cfg, region.area / cfg.n)[1]
    state = matching_state_floats(region, cfg, cfg.n)
    assert state == 2 * cfg.n**2 * (cfg.matching_classes + region.episode_slots)
    need, _ = solve_estimate(region, cfg)
    assert need >= 8 * AGE_STATE_COPIES * state * (steps + 1) > 2 * 1.7e9
    assert PEAK_GIB_REGION < need / 2**30 < 8
