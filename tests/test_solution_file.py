"""The solution file's one module: what solve-mfg writes is what every reader loads, and a
foreign, broken or mismatched file is one line naming it."""

import dataclasses

import numpy as np
import pytest

from mfg.runs.config import UserInputError, dumps_toml, to_mapping
from mfg.solution_file import (
    DIGEST_KEY,
    SOLUTION_KEYS,
    SavedSolution,
    SolutionOptions,
    check_matches,
    check_solved_for,
    has_solution,
    load_solution,
    load_solution_scenario,
    read_value,
    save_solution,
)
from mfg.solver_config import SolverConfig
from mfg.system.layouts import scenario_sensors
from mfg.system.scenario import Scenario

SC = Scenario(num_uavs=5, num_sensors=7, episode_slots=6, sigma=0.0)


def synthetic(n=10, sc=SC) -> SavedSolution:
    c = (np.arange(n) + 0.5) * sc.area / n
    steps = sc.episode_slots
    m = np.full((steps + 1, n, n), 1 / sc.area**2)
    rng = np.random.default_rng(0)
    return SavedSolution(x=c, y=c, t=np.arange(steps + 1) * sc.slot, m=m,
                         vx=rng.normal(size=(steps, n, n)), vy=rng.normal(size=(steps, n, n)),
                         aoi=rng.uniform(0, 5, (steps + 1, sc.num_sensors)),
                         sensors=scenario_sensors(sc), u=rng.normal(size=m.shape))


SOLVER = SolverConfig(n=10)


def write_solved(folder, sol, config):
    """``sol`` and ``config`` as solve-mfg writes them: solution.npz and config.toml."""
    folder.mkdir(exist_ok=True)
    save_solution(folder / "solution.npz", sol, config)
    (folder / "config.toml").write_text(dumps_toml(config))
    return folder


def solved_folder(tmp_path, sc=SC):
    """A solve-mfg folder as solve-mfg writes it: the arrays and config.toml."""
    return write_solved(tmp_path, synthetic(sc=sc),
                        {**to_mapping(sc), "solver": to_mapping(SOLVER)})


def test_round_trip_without_and_with_the_value(tmp_path):
    sol = synthetic()
    solved_folder(tmp_path)
    assert has_solution(tmp_path) and not has_solution(tmp_path / "other")
    with np.load(tmp_path / "solution.npz") as data:
        assert sorted(data.files) == sorted([*SOLUTION_KEYS, DIGEST_KEY])
    back = load_solution(tmp_path)
    for key in SOLUTION_KEYS:
        if key != "u":
            np.testing.assert_array_equal(getattr(back, key), getattr(sol, key))
    assert back.u is None and back.length == pytest.approx(SC.area)
    np.testing.assert_array_equal(read_value(tmp_path, back, "here"), sol.u)


def test_a_solution_without_its_value_is_not_written(tmp_path):
    with pytest.raises(ValueError, match="holds the value u"):
        save_solution(tmp_path / "solution.npz", dataclasses.replace(synthetic(), u=None), {})


def test_broken_files_are_one_line_errors(tmp_path):
    sol = synthetic()
    with pytest.raises(UserInputError, match="does not exist"):
        load_solution(tmp_path / "nothing")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(UserInputError, match="not a solve-mfg .npz archive"):
        load_solution(bad)
    partial = tmp_path / "partial.npz"
    np.savez(partial, x=sol.x)
    with pytest.raises(UserInputError, match="lacks y, t, m"):
        load_solution(partial)
    short = write_solved(tmp_path / "short", dataclasses.replace(sol, u=sol.u[1:]),
                         {**to_mapping(SC), "solver": to_mapping(SOLVER)})
    with pytest.raises(UserInputError, match=r"here: its value u has shape \(6, 10, 10\),"
                                             r" expected \(7, 10, 10\) of finite numbers"):
        read_value(short, load_solution(short), "here")


def test_the_folder_must_be_solved_for_the_scenario(tmp_path):
    folder = solved_folder(tmp_path)
    check_solved_for(folder, dataclasses.replace(SC, seed=SC.seed + 1), "guide")  # seed free
    with pytest.raises(UserInputError, match="guide was solved for num_uavs = 5, the scenario"
                                             " has 6: solve-mfg --set num_uavs=6 first"):
        check_solved_for(folder, dataclasses.replace(SC, num_uavs=6), "guide")
    (folder / "config.toml").unlink()
    with pytest.raises(UserInputError, match="guide has no config.toml"):
        check_solved_for(folder, SC, "guide")


def args(folder, *overrides, seed=None):
    return SolutionOptions(str(folder), overrides, seed)


def test_load_solution_scenario_refuses_a_changed_model_and_an_unused_table(tmp_path):
    from rl.heuristics import HeuristicConfig

    folder = solved_folder(tmp_path)
    sections = {"heuristics": HeuristicConfig}
    sol, scenario, parts = load_solution_scenario(args(folder, "num_uavs=5", seed=9), sections)
    assert scenario == dataclasses.replace(SC, seed=9) and parts["solver"].n == 10
    assert sol.sensors.shape == (SC.num_sensors, 2)
    _, _, parts = load_solution_scenario(args(folder, "heuristics.namas_radius=50"), sections)
    assert parts["heuristics"].namas_radius == 50
    with pytest.raises(UserInputError, match=r"--set heuristics.namas_radius = 50.0 is not"
                                             " used: no heuristic runs here"):
        load_solution_scenario(args(folder, "heuristics.namas_radius=50"), sections,
                               {"heuristics": "no heuristic runs here"})
    with pytest.raises(UserInputError, match="--set solver.n = 12 changes the model the"
                                             " solution was solved for"):
        load_solution_scenario(args(folder, "solver.n=12"), sections)


def test_a_solve_is_written_and_read_back_as_solved(tmp_path):
    """What solve-mfg writes from a solve (mfg.modes.saved_solution) is what a reader loads,
    and it matches the simulator of its scenario."""
    from mfg.modes import saved_solution
    from mfg.nash import make_problem, solve_nash
    from rl.core import SwarmCore

    sc = Scenario(num_uavs=3, num_sensors=5, episode_slots=3)
    problem = make_problem(sc, SolverConfig(n=6, max_iter=2))
    sol = solve_nash(problem)
    write_solved(tmp_path, saved_solution(problem, sol),
                 {**to_mapping(sc), "solver": to_mapping(problem.config)})
    back = load_solution(tmp_path)
    np.testing.assert_array_equal(back.m, sol.flow.m)
    np.testing.assert_array_equal(back.vx, sol.vx)
    np.testing.assert_array_equal(read_value(tmp_path, back, "here"), sol.u)
    check_matches(back, SwarmCore(sc, 1))
