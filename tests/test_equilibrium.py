"""The experiment cells' MFG solve in process (:mod:`compare.engine.equilibrium`): the same
arrays as the ``solve-mfg`` command to the last bit, one solve per settings in a process, and a
folder the solution readers take as the command's."""

from __future__ import annotations

import numpy as np

from compare.engine import equilibrium
from mfg import cli as solve_mfg
from mfg.solution_file import SOLUTION_KEYS, load_solution, solved_config

SCENARIO = {"num_uavs": 3, "num_sensors": 6, "episode_slots": 8, "seed": 2}
SOLVER = {"n": 8, "polling": "matching"}


def test_the_solve_in_process_is_the_commands_and_is_solved_once(tmp_path):
    argv = [a for k, v in SCENARIO.items() for a in ("--set", f"{k}={v}")]
    argv += [a for k, v in SOLVER.items() for a in ("--set", f"solver.{k}={v}")]
    assert solve_mfg.main([*argv, "--no-figures", "--out", str(tmp_path / "command")]) == 0
    scenario, solver = equilibrium.configs(SCENARIO, SOLVER)
    equilibrium.solved.cache_clear()
    equilibrium.solve_into(tmp_path / "here", scenario, solver)
    equilibrium.solve_into(tmp_path / "again", scenario, solver)
    info = equilibrium.solved.cache_info()
    assert (info.misses, info.hits) == (1, 1)  # the second folder took the first solve
    command, here = load_solution(tmp_path / "command"), load_solution(tmp_path / "here")
    for key in SOLUTION_KEYS:
        a, b = getattr(command, key), getattr(here, key)
        if a is not None:
            assert np.array_equal(a, b), key
    assert solved_config(tmp_path / "here", "no config") == solved_config(
        tmp_path / "command", "no config")
