"""The two halves agree on the average AoI: with the polling capacity per UAV scaled as
I_ref / I, the simulator's average AoI approaches the PDE's as the swarm grows
(compare.evaluation.consistency.aoi_gap_vs_swarm_size). Runtimes on the 2-core development machine:
hovering about 5 s, Nash about 10 s.

Both scenarios use a short-range channel (threshold 25 dB: p_link 0.48 at 300 m, 0.003 at
500 m), so where the UAVs are matters, and start from A(0) = 0 (initial_aoi_max = 0), so the
episode-to-episode spread of the initial ages does not hide the gap in the CI."""

import numpy as np
import pytest

from compare.evaluation.consistency import aoi_gap_vs_swarm_size
from mfg.nash import Problem, make_problem, policy_flow, solve_nash
from mfg.runs.config import UserInputError
from mfg.solution_file import SavedSolution
from mfg.solver_config import SolverConfig
from mfg.system.scenario import ChannelConfig, Scenario

SHORT_RANGE = ChannelConfig(threshold_db=25.0)
# Each size runs on its own seed (seed + I), so the first and the last row, the ones asserted on,
# are the same with or without sizes between them: the docstrings' values at I = 40 and 160 were
# measured with SIZES = [10, 40, 160, 640]; leaving those two out saves a quarter of the flying.
SIZES = [10, 640]


def as_solution(problem: Problem, m: np.ndarray, vx: np.ndarray, vy: np.ndarray,
                aoi: np.ndarray) -> SavedSolution:
    c = problem.grid.centres_1d
    return SavedSolution(x=c, y=c, t=problem.times, m=m, vx=vx, vy=vy, aoi=aoi,
                    sensors=problem.ages.sensors)


def hovering_solution(scenario: Scenario, n: int) -> tuple[SavedSolution, Problem]:
    """v = 0 everywhere: the PDE's flow and ages of a hovering swarm from m0."""
    problem = make_problem(scenario, SolverConfig(polling="proportional", n=n, jit=False))
    zero = np.zeros((problem.steps, n, n))
    flow = policy_flow(problem, zero, zero)
    aoi = problem.ages.forward(flow.rho.reshape(problem.steps, -1), problem.a0, problem.dt)
    return as_solution(problem, flow.m, zero, zero, aoi), problem


def test_hovering_swarm_aoi_gap_vanishes_as_the_swarm_grows():
    """Uniform start, v = 0: the PDE density stays uniform (to round-off), the simulator's
    positions are i.i.d. uniform, so the only gap is the finite-I one (Poisson limit and the
    LLN of the positions). Measured (seed 0, 400 episodes): gap 0.32 s (CI 0.09) at I = 10,
    0.031 (0.022) at 40, 0.021 (0.015) at 160, 0.007 (0.013) at I = 640, on a PDE average of
    1.52 s."""
    sc = Scenario(num_uavs=10, num_sensors=5, episode_slots=20, seed=1, initial_aoi_max=0.0,
                  channel=SHORT_RANGE)
    sol, problem = hovering_solution(sc, n=16)
    assert problem.substeps == 1
    np.testing.assert_allclose(sol.m, 1.0 / sc.area**2, rtol=1e-12)
    rows = aoi_gap_vs_swarm_size(sol, sc, SIZES, reference_uavs=10, episodes=400, seed=0)
    assert [r.poll_capacity for r in rows] == [1.0, 0.015625]
    first, last = rows[0], rows[-1]
    assert first.gap > 2 * first.sim_ci95  # at I = 10, capacity 1, the gap is real ...
    assert abs(last.gap) < 2 * last.sim_ci95 and abs(last.gap) < 0.01 * last.pde_aoi
    assert abs(last.gap) < first.gap / 10  # ... and it is gone at I = 640


@pytest.fixture(scope="module")
def nash_rows():
    sc = Scenario(num_uavs=10, num_sensors=20, episode_slots=20, seed=1, initial_aoi_max=0.0,
                  channel=SHORT_RANGE)
    problem = make_problem(sc, SolverConfig(polling="proportional", n=32, rtol=1e-4))
    nash = solve_nash(problem)
    assert nash.converged and problem.substeps == 1
    sol = as_solution(problem, nash.flow.m, nash.vx, nash.vy, nash.aoi)
    speed = np.hypot(nash.vx, nash.vy)
    mean_speed = np.sum(speed * problem.acting(nash.flow.m)) * problem.grid.h**2 / problem.steps
    assert mean_speed > 1.0  # m/s: the swarm moves
    return aoi_gap_vs_swarm_size(sol, sc, SIZES, reference_uavs=10, episodes=200, seed=0)


def test_nash_swarm_aoi_approaches_the_pde_as_the_swarm_grows(nash_rows):
    """The Nash feedback of a 32 x 32 solve, flown by MFGPolicy(polling="expected").
    Measured (seed 0, 200 episodes; PDE 2.965 s, implicit transport): gap 0.55 s (CI 0.07) at
    I = 10, 0.095 (0.046) at 40, 0.019 (0.037) at 160, 0.011 (0.036) at 640. With 400
    episodes: 0.007 (0.026) at I = 640 and -0.000 (0.026) at I = 2560: no bias of the PDE's
    own discretisation shows at this resolution (the explicit transport, polling from the
    step's start, left -1.7% +- 0.8% at I = 2560)."""
    first, last = nash_rows[0], nash_rows[-1]
    assert first.gap > 4 * first.sim_ci95
    assert abs(last.gap) < 2 * last.sim_ci95 + 0.01 * last.pde_aoi
    assert abs(last.gap) < first.gap / 10


def test_sizes_below_the_reference_are_refused():
    sc = Scenario(num_uavs=10, num_sensors=3, episode_slots=2)
    sol, _ = hovering_solution(sc, n=4)
    with pytest.raises(UserInputError, match=r"I = 5 is out of range: allowed \[reference_uavs"):
        aoi_gap_vs_swarm_size(sol, sc, [5, 20], reference_uavs=10, episodes=2)


@pytest.mark.parametrize("spread", [0.0, 1.0])
def test_hovering_swarm_aoi_gap_vanishes_with_poisson_sampling_too(spread):
    """Sensors sampling at lambda = 0.5 /s (docs/model.md §3's option): the PDE's age step
    e^{-kappa dt}(a - s) + s + dt with s the newest sample's expected age is again the
    simulator's mean in the limit. Measured (seed 0, 1600 episodes; PDE 3.214 s): gap 0.30 s
    (CI 0.04) at I = 10, 0.009 (0.018) at 160, 0.004 (0.018) at 640; seed 1 the same. With
    heterogeneous rates (log-normal spread 1, one rate per sensor in both halves) the same
    check holds."""
    sc = Scenario(num_uavs=10, num_sensors=5, episode_slots=20, seed=1, initial_aoi_max=0.0,
                  channel=SHORT_RANGE, sampling_rate=0.5, sampling_rate_spread=spread)
    sol, _ = hovering_solution(sc, n=16)
    first, last = aoi_gap_vs_swarm_size(sol, sc, [10, 640], reference_uavs=10, episodes=800,
                                        seed=0)
    assert first.gap > 2 * first.sim_ci95
    assert abs(last.gap) < 2 * last.sim_ci95 and abs(last.gap) < 0.01 * last.pde_aoi
    assert abs(last.gap) < first.gap / 4
