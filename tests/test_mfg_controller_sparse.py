"""The MFG controller's matching rule on large swarms: its sparse path (neighbour lists and the
auction, rl/sparse_assignment.py) against its dense Hungarian path on the same episodes."""

import numpy as np
import pytest

from mfg.runs.config import UserInputError, dumps_toml, to_mapping
from mfg.solution_file import SavedSolution, SolutionOptions, save_solution
from mfg.solver_config import SolverConfig
from mfg.system.layouts import scenario_sensors
from mfg.system.scenario import Scenario
from rl.evaluate import evaluate
from rl.memory import evaluation_bytes
from rl.mfg_motion import Lookahead
from rl.mfg_policy import MFGPolicy, controller_pairs
from rl.run_api import flown_solution


def field(sc: Scenario, n: int = 8) -> SavedSolution:
    """A swirling feedback field (so the UAVs move and the lists age) and a value u with a
    slope, on ``sc``'s sensors: what the controller reads of a solution."""
    h = sc.area / n
    c = (np.arange(n) + 0.5) * h
    xx, yy = np.meshgrid(c, c, indexing="ij")
    steps = sc.episode_slots
    swirl_x = np.broadcast_to(-(yy - sc.area / 2) / sc.area * 20.0, (steps, n, n))
    swirl_y = np.broadcast_to((xx - sc.area / 2) / sc.area * 20.0, (steps, n, n))
    u = np.broadcast_to(xx / sc.area, (steps + 1, n, n))
    return SavedSolution(x=c, y=c, t=np.arange(steps + 1) * sc.slot,
                         m=np.full((steps + 1, n, n), 1 / sc.area**2),
                         vx=swirl_x.copy(), vy=swirl_y.copy(),
                         aoi=np.zeros((steps + 1, sc.num_sensors)),
                         sensors=scenario_sensors(sc), u=u.copy())


SC = Scenario(num_uavs=20, num_sensors=200, area=2500.0, episode_slots=12)


@pytest.mark.parametrize("motion", ["feedback", "lookahead"])
def test_sparse_path_with_every_link_flies_as_the_dense_one(motion):
    """Tolerance 0 admits every pair: the sparse path picks the Hungarian's sensors, so the
    same episodes give the same AoI to the last digit, for either motion."""
    sol = field(SC)
    kw = {"polling": "matching", "motion": motion, "lookahead": Lookahead(horizon=2)}
    dense = evaluate(MFGPolicy(sol, **kw), SC, 3, 0)
    sparse_policy = MFGPolicy(sol, link_tolerance=0.0, sparse_pairs=0, **kw)
    sparse = evaluate(sparse_policy, SC, 3, 0)
    assert sparse_policy.sparse is not None  # it did take the sparse path
    assert np.array_equal(sparse.avg_aoi, dense.avg_aoi)


def test_sparse_path_at_the_tolerance_scores_within_half_a_percent():
    """With links below 1% dropped, the same episodes score within 0.5% of the dense path."""
    sol = field(SC)
    dense = evaluate(MFGPolicy(sol, polling="matching"), SC, 3, 0)
    near = evaluate(MFGPolicy(sol, polling="matching", sparse_pairs=0), SC, 3, 0)
    assert abs(near.mean / dense.mean - 1.0) < 0.005


def test_the_small_swarm_keeps_the_dense_path():
    """Below heuristics.sparse_pairs the controller runs the dense path it always ran."""
    policy = MFGPolicy(field(SC), polling="matching")
    evaluate(policy, SC, 1, 0)
    assert policy.sparse is None


def test_the_region_controller_fits_the_memory_check():
    """I = 20,000, J = 100,000 on 31.6 km: the matching rule's lists fit in 8 GB (every pair
    would need about 100 GB); the continuum rules still count every pair."""
    region = Scenario(num_uavs=20000, num_sensors=100000, area=31623.0)
    pairs = controller_pairs("matching", region, 0.01, 250_000)
    assert evaluation_bytes(region, 2, pairs_per_uav=pairs) < 8 * 2**30
    assert controller_pairs("sample", region, 0.01, 250_000) == region.num_sensors
    assert controller_pairs("matching", Scenario(), 0.01, 250_000) == Scenario().num_sensors


def test_a_solution_command_takes_the_sparse_keys_and_refuses_the_others(tmp_path):
    """``evaluate-mfg --set heuristics.link_tolerance=...`` reaches the controller; a
    heuristic's own key (no heuristic runs there) is still refused."""
    sc = Scenario(num_uavs=4, num_sensors=10, episode_slots=4)
    config = {**to_mapping(sc), "solver": to_mapping(SolverConfig(n=4))}
    save_solution(tmp_path / "solution.npz", field(sc, 4), config)
    (tmp_path / "config.toml").write_text(dumps_toml(config))
    keys = ("heuristics.link_tolerance=0.05", "heuristics.sparse_pairs=0")
    _, _, parts = flown_solution(SolutionOptions(str(tmp_path), keys, None), "cmd")
    assert parts["heuristics"].link_tolerance == 0.05 and parts["heuristics"].sparse_pairs == 0
    other = SolutionOptions(str(tmp_path), ("heuristics.namas_radius=5",), None)
    with pytest.raises(UserInputError, match="no heuristic runs"):
        flown_solution(other, "cmd")
