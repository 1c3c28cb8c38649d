"""The MFG controller's motion rules (rl/mfg_motion.py): the refusals, determinism, and what the
lookahead does that v* does not."""

import json
from dataclasses import replace

import numpy as np
import pytest

from compare.cli import main as compare_main
from mfg.cli import main as solve_main
from mfg.runs.config import UserInputError
from mfg.solution_file import SavedSolution, load_solution
from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.evaluate import evaluate
from rl.heuristics import Matching
from rl.mfg_motion import DEFAULT_LOOKAHEAD, HORIZON_CHOICES, Lookahead
from rl.mfg_policy import MFGPolicy, pick_horizon, with_value
from tests.tiny_runs import one_line_error

TINY = ["--set", "num_uavs=4", "--set", "num_sensors=6", "--set", "episode_slots=6",
        "--set", "solver.n=8"]
SC = Scenario(num_uavs=4, num_sensors=6, episode_slots=6)


@pytest.fixture(scope="module")
def solution(tmp_path_factory):
    out = tmp_path_factory.mktemp("sol") / "matching"
    assert solve_main([*TINY, "--set", "solver.polling=matching", "--out", str(out),
                       "--no-figures"]) == 0
    return out


def exit_code(argv: list[str]) -> int:
    """``mfaoi-compare``'s exit status, whether it returns it or argparse exits with it."""
    try:
        return compare_main(argv)
    except SystemExit as exc:
        return int(exc.code)


def test_bad_motion_values_are_refused_in_one_line(solution, tmp_path, capsys):
    sol = load_solution(solution)
    with pytest.raises(UserInputError, match=r"motion = 'fly' is not allowed: expected"
                                             r" feedback, lookahead"):
        MFGPolicy(sol, polling="matching", motion="fly")
    with pytest.raises(UserInputError, match=r"needs the solution's value u"):
        MFGPolicy(sol, polling="matching", motion="lookahead")  # read without u
    with pytest.raises(UserInputError, match=r"needs polling = 'matching', got 'sample'"):
        MFGPolicy(with_value(solution, sol), polling="sample", motion="lookahead")
    with pytest.raises(UserInputError, match=r"horizon = -1 is out of range: allowed"
                                             r" integers in \[0, 10000\]"):
        Lookahead(horizon=-1)
    with pytest.raises(UserInputError, match=r"speed_levels = 0 is out of range"):
        Lookahead(speed_levels=0)
    with pytest.raises(UserInputError, match=r"horizon = 2.5 is out of range"):
        Lookahead(horizon=2.5)
    common = ["evaluate-mfg", "--solution", str(solution), "--eval-episodes", "4"]
    for extra, words in ((["--motion", "fly"], ("--motion", "feedback", "lookahead")),
                         (["--motion", "lookahead", "--lookahead-horizon", "-3"],
                          ("horizon = -3", "[0, 10000]")),
                         (["--motion", "lookahead", "--lookahead-horizon", "soon"],
                          ("--lookahead-horizon", "auto", "'soon'"))):
        capsys.readouterr()
        assert exit_code([*common, *extra, "--out", str(tmp_path / "no")]) == 2
        one_line_error(capsys, *words)
        assert not (tmp_path / "no").exists()
    prop = tmp_path / "prop"
    assert solve_main([*TINY, "--set", "solver.polling=proportional", "--out", str(prop),
                       "--no-figures"]) == 0
    capsys.readouterr()
    assert compare_main(["evaluate-mfg", "--solution", str(prop), "--eval-episodes", "4",
                         "--motion", "lookahead", "--out", str(tmp_path / "no")]) == 2
    one_line_error(capsys, "polling = 'matching'", "'sample'")
    assert not (tmp_path / "no").exists()


def test_lookahead_is_deterministic_and_the_cli_scores_the_policy(solution, tmp_path):
    runs = []
    for name in ("a", "b"):
        out = tmp_path / name
        assert compare_main(["evaluate-mfg", "--solution", str(solution), "--eval-episodes",
                             "6", "--motion", "lookahead", "--lookahead-horizon", "3",
                             "--no-progress", "--out", str(out)]) == 0
        runs.append(out)
    assert (runs[0] / "episodes.csv").read_text() == (runs[1] / "episodes.csv").read_text()
    summary = json.loads((runs[0] / "summary.json").read_text())
    assert summary["motion"] == "lookahead" and summary["lookahead_horizon"] == 3
    sol = with_value(solution, load_solution(solution))
    pol = MFGPolicy(sol, polling="matching", motion="lookahead", lookahead=Lookahead(3))
    ref = evaluate(pol, SC, 6, seed=SC.seed)
    assert summary["avg_aoi_mean"] == pytest.approx(ref.mean, rel=1e-12)


def test_auto_horizon_is_picked_on_its_own_episodes_and_recorded(solution, tmp_path):
    """--lookahead-horizon auto: the horizon pick_horizon returns (one of HORIZON_CHOICES, the
    same on every call), recorded in summary.json, and the evaluation is the lookahead at it."""
    sol = with_value(solution, load_solution(solution))
    picked = pick_horizon(sol, SC, SC.seed)
    assert picked in HORIZON_CHOICES and pick_horizon(sol, SC, SC.seed) == picked
    out = tmp_path / "auto"
    assert compare_main(["evaluate-mfg", "--solution", str(solution), "--eval-episodes", "6",
                         "--motion", "lookahead", "--lookahead-horizon", "auto",
                         "--no-progress", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["lookahead_horizon"] == picked and summary["lookahead_horizon_picked"]
    pol = MFGPolicy(sol, polling="matching", motion="lookahead", lookahead=Lookahead(picked))
    assert summary["avg_aoi_mean"] == pytest.approx(evaluate(pol, SC, 6, SC.seed).mean,
                                                    rel=1e-12)


def test_lookahead_restricted_to_speed_zero_is_the_hovering_matching_heuristic(solution):
    sol = with_value(solution, load_solution(solution))
    pol = MFGPolicy(sol, polling="matching", motion="lookahead",
                    lookahead=Lookahead(speed_levels=1))
    hover = evaluate(Matching(0.0), SC, 8, seed=3)
    np.testing.assert_array_equal(evaluate(pol, SC, 8, seed=3).avg_aoi, hover.avg_aoi)


def one_uav_solution(sc: Scenario, sensors: np.ndarray, vx: float = 0.0,
                     u_slope: float = 0.0, n: int = 10) -> SavedSolution:
    """A synthetic solution: v* = (vx, 0) everywhere, u(x, t) = -u_slope x (t < T), 0 at T."""
    c = (np.arange(n) + 0.5) * sc.area / n
    k = sc.episode_slots
    u = np.broadcast_to(-u_slope * c[:, None], (k + 1, n, n)).copy()
    u[-1] = 0.0
    return SavedSolution(x=c, y=c, t=np.arange(k + 1) * sc.slot,
                         m=np.full((k + 1, n, n), 1 / sc.area**2),
                         vx=np.full((k, n, n), vx), vy=np.zeros((k, n, n)),
                         aoi=np.zeros((k + 1, len(sensors))), sensors=sensors, u=u)


def first_action(sol: SavedSolution, sc: Scenario, start: np.ndarray, ages: np.ndarray,
                 motion: str, lookahead: Lookahead = DEFAULT_LOOKAHEAD):
    core = SwarmCore(sc, 1, sensors=sol.sensors)
    core.reset(np.random.default_rng(0))
    core.state.pos[:] = start
    core.state.aoi[:] = ages
    pol = MFGPolicy(sol, polling="matching", motion=motion, lookahead=lookahead)
    pol.reset(core, np.random.default_rng(0))
    return pol.act(core)


def test_lookahead_flies_toward_a_far_old_sensor_where_v_star_hovers():
    """One UAV, its assigned sensor 500 m east at age 40 (the near one is fresh), v* = 0 and
    a flat u: v* hovers; the lookahead flies east, and it is the horizon of realised gain that
    makes it fly (with h = 0 the speed penalty of this slot's poll keeps it slower)."""
    sc = Scenario(num_uavs=1, num_sensors=2, episode_slots=20, sigma=0.0)
    sensors = np.array([[260.0, 500.0], [750.0, 500.0]])
    sol = one_uav_solution(sc, sensors)
    start, ages = np.array([250.0, 500.0]), np.array([1.0, 40.0])
    _, speed, sensor = first_action(sol, sc, start, ages, "feedback")
    assert sensor[0, 0] == 1 and speed[0, 0] == 0.0
    heading, fly, sensor = first_action(sol, sc, start, ages, "lookahead")
    assert sensor[0, 0] == 1 and fly[0, 0] > 0.3 * sc.v_max
    assert abs(heading[0, 0]) < 1e-12  # due east, toward the sensor
    _, myopic, _ = first_action(sol, sc, start, ages, "lookahead", Lookahead(horizon=0))
    assert myopic[0, 0] < fly[0, 0]


def test_lookahead_follows_the_equilibrium_value_beside_its_sensor():
    """A UAV right above its assigned sensor (nothing to gain by moving toward it) flies along
    v* when the equilibrium's value u falls steeply that way, and hovers when u is flat."""
    sc = Scenario(num_uavs=1, num_sensors=1, episode_slots=20, sigma=0.0)
    sensors = np.array([[500.0, 500.0]])
    start, ages = np.array([500.0, 500.0]), np.array([5.0])
    steep = one_uav_solution(sc, sensors, vx=1.0, u_slope=1.0)
    heading, speed, _ = first_action(steep, sc, start, ages, "lookahead")
    assert speed[0, 0] > 0 and abs(heading[0, 0]) < 1e-12  # east, along v* and down u
    flat = replace(steep, u=np.zeros_like(steep.u))
    assert first_action(flat, sc, start, ages, "lookahead")[1][0, 0] == 0.0


def test_lookahead_reads_the_value_where_v_star_carries_the_uav():
    """u(X_h(x'), t + 1 + h): v* flies east at v_max and u falls only beyond x = 550 m, which a
    UAV at 480 m reaches by v* within h = 8 slots but not in one; above its own sensor it
    then flies east at h = 8 (the value where the plan takes it) and hovers at h = 0 (u read
    at x' after one slot, flat there)."""
    sc = Scenario(num_uavs=1, num_sensors=1, episode_slots=20, sigma=0.0)
    start, ages = np.array([480.0, 500.0]), np.array([5.0])
    sol = one_uav_solution(sc, start[None], vx=sc.v_max)
    far_slope = np.maximum(0.0, sol.x - 550.0)[:, None]  # u = -(x - 550 m)+ at every t < T
    u = np.broadcast_to(-far_slope, sol.u.shape).copy()
    u[-1] = 0.0
    sol = replace(sol, u=u)
    heading, speed, _ = first_action(sol, sc, start, ages, "lookahead", Lookahead(horizon=8))
    assert speed[0, 0] > 0 and abs(heading[0, 0]) < 1e-12
    assert first_action(sol, sc, start, ages, "lookahead", Lookahead(horizon=0))[1][0, 0] == 0.0


def _solve_and_fly(tmp_path, capsys, sets: list[str], episodes: int = 20):
    """solve-mfg with ``sets`` (KEY=V) into ``tmp_path / "sol"``, then evaluate-mfg on
    ``episodes`` episodes: (what evaluate-mfg printed, its summary, the solution folder)."""
    out = tmp_path / "sol"
    args = [a for kv in sets for a in ("--set", kv)]
    assert solve_main([*args, "--out", str(out), "--no-figures"]) == 0
    capsys.readouterr()
    assert compare_main(["evaluate-mfg", "--solution", str(out), "--eval-episodes",
                         str(episodes), "--out", str(tmp_path / "ev"), "--no-progress"]) == 0
    summary = json.loads((tmp_path / "ev" / "summary.json").read_text())
    return capsys.readouterr().out, summary, out


def test_a_prediction_below_every_policys_bound_is_said(tmp_path, capsys):
    """One UAV and one sensor: the PDE's prediction lies below rl/bound.py's lower bound for
    every policy on the evaluation's episodes, and evaluate-mfg says so in one line (the
    summary holds both numbers)."""
    said, summary, _ = _solve_and_fly(tmp_path, capsys, [
        "num_uavs=1", "num_sensors=1", "episode_slots=8", "solver.n=8",
        "solver.polling=matching"])
    assert summary["pde_average_aoi"] < summary["bound_avg_aoi_mean"]
    assert "lies below the lower bound of every policy" in said


def test_a_prediction_far_from_the_swarm_is_said(tmp_path, capsys):
    """Position noise of 1,000 m a slot moves each UAV after its sensor is chosen, which the
    mean-field assignment does not see: the prediction lies far below the swarm's score, and
    evaluate-mfg says so in one line; within the CI and 10% nothing is said."""
    from compare.evaluation.mfg_flight import prediction_miss

    said, summary, _ = _solve_and_fly(tmp_path, capsys,
                                      ["sigma=1000", "episode_slots=8", "solver.n=16"])
    assert summary["pde_average_aoi"] < 0.6 * summary["avg_aoi_mean"]
    assert "% below what the swarm flying its controller scores" in said
    assert prediction_miss(2.49, 2.60, 0.05) is None  # 4% off: nothing said
    assert prediction_miss(2.49, 2.90, 0.30) is None  # 14% off, but 10% beyond the CI is not
    assert "above" in prediction_miss(3.49, 2.90, 0.05)


def test_flying_a_solve_that_did_not_converge_says_so(tmp_path, capsys):
    """A solve stopped at solver.max_iter = 1 is flown as asked, and evaluate-mfg says that
    its controller is not an equilibrium's; a folder without a summary says nothing."""
    from compare.evaluation.mfg_flight import solve_message

    said, _, out = _solve_and_fly(tmp_path, capsys,
                                  ["episode_slots=8", "solver.n=8", "solver.max_iter=1"], 4)
    assert "the solution flown did not converge (nash: NOT converged" in said
    (out / "summary.json").unlink()
    assert solve_message(out) is None
