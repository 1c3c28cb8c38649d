"""evaluate-mfg and density refuse a --set that changes the model the solution was solved for,
naming the field and both values; restating a value or the run's seed is fine (issue 11,
row 3)."""

import pytest

from compare.cli import main as compare_main
from mfg.cli import main as solve_main

TINY = ["--set", "num_uavs=4", "--set", "num_sensors=6", "--set", "episode_slots=4",
        "--set", "solver.n=8"]


@pytest.fixture(scope="module")
def solution(tmp_path_factory):
    out = tmp_path_factory.mktemp("sol") / "mfg"
    assert solve_main([*TINY, "--out", str(out), "--no-figures"]) == 0
    return out


@pytest.mark.parametrize("command", ["evaluate-mfg", "density"])
@pytest.mark.parametrize("setting, fragment", [
    ("num_uavs=5", "num_uavs = 5 changes the model the solution was solved for (num_uavs = 4"),
    ("uav_start=depot", "uav_start = 'depot' changes the model the solution was solved for"
                        " (uav_start = 'uniform'"),
    ("channel.threshold_db=30", "channel.threshold_db = 30.0 changes the model the solution"
                                " was solved for (channel.threshold_db = 15.0"),
    ("solver.polling_temperature=2", "solver.polling_temperature = 2.0 changes the model"),
    ("solver.max_iter=7", "solver.max_iter = 7 changes the model"),
    ("heuristics.namas_radius=100", "heuristics.namas_radius = 100.0 is not used"),
])
def test_a_changed_model_is_refused(solution, tmp_path, capsys, command, setting, fragment):
    code = compare_main([command, "--solution", str(solution), "--set", setting,
                         "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert code == 2 and fragment in err and err.count("\n") == 1, err
    assert list(tmp_path.iterdir()) == []


def test_restating_the_solution_and_a_heuristic_setting_are_accepted(solution, tmp_path):
    assert compare_main(["evaluate-mfg", "--solution", str(solution), "--set", "num_uavs=4",
                         "--set", "solver.n=8", "--set", "channel.threshold_db=15",
                         "--eval-episodes", "2", "--out", str(tmp_path / "a")]) == 0
    assert compare_main(["density", "--solution", str(solution), "--policy", "namas",
                         "--set", "heuristics.namas_radius=100", "--eval-episodes", "2",
                         "--out", str(tmp_path / "b")]) == 0
