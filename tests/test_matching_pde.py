"""Polling as a mean-field assignment (mfg/matching.py, docs/model.md §4b): the transport
program against an independent LP solver, its dual potential as the marginal value of a UAV
(the gain of the game), the entropic smoothing's limit, the age step, and the Nash equilibrium
built on it (exploitability exact: the HJB's value is the forward cost of its own policy)."""

import dataclasses

import numpy as np
import pytest
from scipy import sparse
from scipy.optimize import linprog

from mfg.assignment_program import entropic_assignment, exact_assignment, transport_duals
from mfg.nash import flow_cost, make_problem, nash_coupling, policy_flow, solve_nash
from mfg.solver_config import SolverConfig
from mfg.system.scenario import Scenario


def highs_value(w, supply, cap):
    """The program's optimal value by HiGHS (an independent solver)."""
    n, m = w.shape
    rows = sparse.kron(sparse.eye(n), np.ones((1, m)))
    cols = sparse.kron(np.ones((1, n)), sparse.eye(m))
    res = linprog(-w.ravel(), A_ub=sparse.vstack([rows, cols]).tocsr(),
                  b_ub=np.concatenate([supply, cap]), bounds=(0, None), method="highs")
    assert res.status == 0
    return -res.fun


def instance(seed, n=12, m=9, supply_total=2.0, cap_each=0.25):
    rng = np.random.default_rng(seed)
    w = rng.uniform(0.0, 30.0, (n, m))
    supply = rng.dirichlet(np.ones(n)) * supply_total
    return w, supply, np.full(m, cap_each)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("supply_total", [0.7, 2.0, 5.0])  # below, near and above capacity
def test_exact_program_is_optimal_against_highs_with_optimal_duals(seed, supply_total):
    w, supply, cap = instance(seed, supply_total=supply_total)
    pi, psi = exact_assignment(w, supply, cap)
    assert np.all(pi >= -1e-12)
    assert np.all(pi.sum(axis=1) <= supply + 1e-9) and np.all(pi.sum(axis=0) <= cap + 1e-9)
    value = float((pi * w).sum())
    assert value == pytest.approx(highs_value(w, supply, cap), rel=1e-9)
    phi = np.maximum((w - psi).max(axis=1), 0.0)
    assert np.all(psi >= 0.0) and np.all(phi[:, None] + psi >= w - 1e-9)  # dual feasible
    assert phi @ supply + psi @ cap == pytest.approx(value, rel=1e-9)  # no duality gap


def test_column_generation_equals_the_full_program():
    w, supply, cap = instance(7, n=20, m=40, supply_total=3.0)
    full, _ = transport_duals(w, supply, cap)
    pi, _ = exact_assignment(w, supply, cap, start=np.array([0, 1]))  # a poor start
    assert (pi * w).sum() == pytest.approx((full * w).sum(), rel=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_dual_potential_is_the_marginal_value_of_a_uav(seed):
    """phi(x) = dV/ds_x (the envelope theorem), by finite differences of HiGHS's optimum:
    the gain the game gives a UAV is what one more UAV at x adds to the assignment."""
    w, supply, cap = instance(seed, supply_total=1.5)
    _, psi = exact_assignment(w, supply, cap)
    phi = np.maximum((w - psi).max(axis=1), 0.0)
    base, delta = highs_value(w, supply, cap), 1e-6
    for x in range(0, 12, 3):
        bumped = supply.copy()
        bumped[x] += delta
        assert (highs_value(w, bumped, cap) - base) / delta == pytest.approx(phi[x], abs=1e-4)


@pytest.mark.parametrize("seed", range(3))
def test_prices_are_the_least_optimal_ones_and_phi_the_left_derivative(seed):
    """On a degenerate program (equal supplies whose sum meets the capacity: the hovering
    start's case) the optimal duals are a face; the prices returned are its least element, so
    each cell's potential is the value the assignment loses without its last unit of supply
    (the left derivative by finite differences of HiGHS's optimum), and no other optimal dual
    (the network simplex's own vertex) has a smaller price anywhere."""
    rng = np.random.default_rng(seed)
    n, m = 10, 8
    w = np.round(rng.uniform(0.0, 30.0, (n, m)), 1)
    supply, cap = np.full(n, 0.2), np.full(m, 0.25)  # 2.0 = capacity: degenerate
    pi, psi = exact_assignment(w, supply, cap)
    _, vertex = transport_duals(w, supply, cap)
    phi = np.maximum((w - psi).max(axis=1), 0.0)
    value = float((pi * w).sum())
    assert np.all(phi[:, None] + psi >= w - 1e-9)
    assert phi @ supply + psi @ cap == pytest.approx(value, rel=1e-9)  # optimal
    assert np.all(psi <= vertex + 1e-9)
    base, delta = highs_value(w, supply, cap), 1e-6
    for x in range(n):
        less = supply.copy()
        less[x] -= delta
        assert (base - highs_value(w, less, cap)) / delta == pytest.approx(phi[x], abs=1e-4)


def test_entropic_program_tends_to_the_exact_one():
    w, supply, cap = instance(1, supply_total=1.5)
    exact = float((exact_assignment(w, supply, cap)[0] * w).sum())
    gaps = []
    for tau in (1.0, 0.3, 0.1, 0.03):
        pi, psi = entropic_assignment(w, supply, cap, tau)
        pi = np.where(pi < 1e-200, 0.0, pi)  # (no underflow in the products below)
        assert np.allclose(pi.sum(axis=1), supply, rtol=1e-9)  # every unit of supply polls
        assert np.all(pi.sum(axis=0) <= cap * (1 + 1e-6))
        gaps.append(exact - float((pi * w).sum()))
    assert all(g >= -1e-9 for g in gaps)  # the exact program is the best
    assert gaps[-1] < 0.05 * gaps[0] and np.all(np.diff(gaps) < 0)


SCENARIO = Scenario(num_uavs=6, num_sensors=15, episode_slots=10, area=800.0, seed=3)


def matching_problem(**kw):
    return make_problem(SCENARIO, SolverConfig(n=kw.pop("n", 12), polling="matching", **kw))


def test_age_bins_conserve_each_sensors_mass_and_refresh_at_most_one_poll_per_sensor():
    pr = matching_problem()
    zero = np.zeros((pr.steps, 12, 12))
    flow = policy_flow(pr, zero, zero)
    a, prices = pr.ages.run(flow.rho.reshape(pr.steps, -1), pr.a0, pr.dt)
    ages, mass = pr.ages.split(a)  # (K+1, J, C)
    R = pr.ages.age_classes
    assert np.all(mass >= 0.0) and mass.sum(axis=2) == pytest.approx(np.ones((pr.steps + 1, 15)))
    for k in range(pr.steps):  # every bin ages by a slot; the slot's refresh bin is fresh
        held = mass[k] > 0.0
        assert np.allclose((ages[k + 1] - ages[k])[held], SCENARIO.slot)
        assert np.allclose(ages[k + 1][:, R + k], SCENARIO.slot)
        fresh = mass[k + 1][:, R + k]  # the share of each sensor refreshed in slot k
        assert np.all(fresh <= 1.0 + 1e-12)
        assert fresh.sum() <= SCENARIO.num_uavs + 1e-9  # as many as the swarm can poll
        # the expected age steps as the simulator's recurrence: a refreshed share's age
        # (generate-at-will: its removable age) is removed, everything grows by a slot
        moved = np.where(held, mass[k] - mass[k + 1], 0.0)
        moved[:, R + k] = 0.0
        assert np.all(moved >= -1e-12)
        removed = (moved * ages[k]).sum(axis=1)
        assert pr.ages.sensor_ages(a[k + 1]) == pytest.approx(
            pr.ages.sensor_ages(a[k]) + SCENARIO.slot - removed)
    assert np.all(prices >= 0.0)
    # classes are quantile bins of U[0, A0_max]: their mean is the expected initial age
    assert pr.ages.sensor_ages(pr.a0) == pytest.approx(np.full(15, 20.0))


def test_a_partly_refreshed_sensor_keeps_its_old_share_at_its_old_age():
    """A poll that fails leaves the sensor at its old age in that share of the episodes: the
    bins hold the mixture, where one expected age per class would average it away."""
    pr = matching_problem(matching_classes=1, n=4)
    R, J = 1, pr.ages.num_sensors
    P = np.full_like(pr.ages.P, 0.5)  # every poll fails half the time
    model = dataclasses.replace(pr.ages, P=P, num_uavs=1, _warm={})
    rho = np.full((pr.steps, pr.grid.size), 1.0 / (pr.grid.size * pr.grid.h**2))
    ages, mass = model.split(model.run(rho, pr.a0, pr.dt)[0])
    polled = np.flatnonzero(mass[1][:, R] > 0.0)
    assert mass[1][polled, R].sum() == pytest.approx(0.5)  # one poll, half of it succeeds
    assert ages[1][polled, 0] == pytest.approx(20.0 + SCENARIO.slot)  # the rest stays old
    assert ages[1][polled, R] == pytest.approx(SCENARIO.slot)
    assert mass[1][polled, 0] == pytest.approx(1.0 - mass[1][polled, R])
    assert mass.shape[1:] == (J, R + SCENARIO.episode_slots)


def test_nash_with_matching_converges_and_its_exploitability_is_exact():
    pr = matching_problem()
    sol = solve_nash(pr)
    e = np.array([r["exploitability"] for r in sol.history])
    assert sol.converged and np.all(e >= -1e-12)
    assert sol.aoi.shape == (pr.steps + 1, 15)
    # the HJB's value (backward) is the cost of its own policy along its FPK flow (forward),
    # against the population's assignment: exact discrete duality, so the exploitability is
    cp = nash_coupling(pr, sol.flow)
    u, vx, vy = pr.hjb.solve(cp.c, cp.f)
    value = float(np.sum(pr.m0 * u[0]) * pr.grid.h**2)
    assert flow_cost(pr, cp, policy_flow(pr, vx, vy)) == pytest.approx(value, rel=1e-10)
    # and the matching model predicts less AoI than the proportional rule's duplicated polls
    prop = solve_nash(make_problem(SCENARIO, SolverConfig(polling="proportional", n=12)))
    assert sol.metrics["social_cost"] < prop.metrics["social_cost"]


def test_polling_settings_are_checked():
    from mfg.runs.config import UserInputError

    for bad in ({"polling": "random"}, {"matching_classes": 0}, {"matching_temperature": -1.0},
                {"matching_temperature": float("nan")}, {"assignment_n": 1}):
        with pytest.raises(UserInputError):
            SolverConfig(**bad)


TINY = ["--set", "num_uavs=4", "--set", "num_sensors=6", "--set", "episode_slots=6",
        "--set", "solver.n=8"]


def test_solve_mfg_and_evaluate_mfg_with_the_matching_model(tmp_path, capsys):
    """solve-mfg --set solver.polling=matching, then evaluate-mfg flies v* and polls by the
    finite swarm's assignment (its default for this model); a rule of the other model is
    refused naming both, and a proportional solution refuses --polling matching."""
    import json

    from compare.cli import main as compare_main
    from mfg.cli import main as solve_main
    from mfg.solution_file import load_solution
    from rl.evaluate import evaluate
    from rl.mfg_policy import MFGPolicy

    sol = tmp_path / "mfg"
    assert solve_main([*TINY, "--set", "solver.polling=matching", "--out", str(sol),
                       "--no-figures"]) == 0
    out = tmp_path / "eval"
    assert compare_main(["evaluate-mfg", "--solution", str(sol), "--eval-episodes", "6",
                         "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["polling"] == "matching"
    sc = Scenario(num_uavs=4, num_sensors=6, episode_slots=6)
    ref = evaluate(MFGPolicy(load_solution(sol), polling="matching"), sc, 6, seed=sc.seed)
    assert summary["avg_aoi_mean"] == pytest.approx(ref.mean, rel=1e-12)
    capsys.readouterr()
    assert compare_main(["evaluate-mfg", "--solution", str(sol), "--eval-episodes", "6",
                         "--polling", "sample", "--out", str(tmp_path / "no")]) == 2
    err = capsys.readouterr().err
    assert "proportional" in err and "'matching'" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "no").exists()
    prop = tmp_path / "prop"
    assert solve_main([*TINY, "--set", "solver.polling=proportional", "--out", str(prop),
                       "--no-figures"]) == 0
    assert compare_main(["evaluate-mfg", "--solution", str(prop), "--eval-episodes", "6",
                         "--polling", "matching", "--out", str(tmp_path / "no2")]) == 2
    assert "solver.polling = 'proportional'" in capsys.readouterr().err


def test_a_sweep_cells_mfg_controller_flies_its_solutions_polling_model(tmp_path):
    """The pages' simulations (compare.simulations) fly an mfg cell's solution as every other
    command does: a matching solution polls by the assignment, a proportional one samples."""
    import shutil

    from compare.evaluation.page_records import load_controller
    from mfg.cli import main as solve_main

    for polling, rule in (("matching", "matching"), ("proportional", "sample")):
        cell = tmp_path / polling
        assert solve_main([*TINY, "--set", f"solver.polling={polling}", "--out",
                           str(cell / "solution"), "--no-figures"]) == 0
        (cell / "run").mkdir()
        shutil.copy(cell / "solution" / "config.toml", cell / "run" / "config.toml")
        policy, scenario = load_controller(cell, "mfg")
        assert policy.polling == rule and scenario.num_uavs == 4


def test_cooperative_mode_with_the_matching_model_is_refused_before_any_output(tmp_path,
                                                                                capsys):
    from mfg.cli import main as solve_main

    out = tmp_path / "coop"
    assert solve_main([*TINY, "--set", "solver.polling=matching", "--mode", "both",
                       "--out", str(out)]) == 2
    assert "--mode both needs solver.polling = 'proportional'" in capsys.readouterr().err
    assert not out.exists()


def test_matching_prediction_and_the_swarm_converge_as_density_grows():
    """The limit in which the simulator's score of the matching model's policy converges to
    the PDE's prediction: I and J growing together at fixed J / I = 5 on a fixed field (the
    UAV density grows, so what the continuum gives every sensor, a fraction of a UAV close by,
    is what a finite swarm has too). Hovering UAVs from a uniform start (the equilibrium's
    motion is worth < 0.1% here); the swarm polls by the finite assignment on its realised
    ages, the controller of a hovering solution. Measured with the age bins: gaps -22.8%,
    -8.9%, -2.7%, -0.8% at I = 5, 10, 20, 40 (-20.4%, -7.2%, -1.8%, -0.7% before). On a
    field growing with I at fixed density the gap does not fall (before the bins: -0.2%,
    -1.7%, -1.9% at I = 5, 20, 80): the continuum keeps a fraction of a UAV near every
    sensor, which a swarm at that density never has."""
    from rl.evaluate import evaluate
    from rl.methods import make_heuristic

    gaps = []
    for num_uavs in (5, 10, 20, 40):
        sc = Scenario(num_uavs=num_uavs, num_sensors=5 * num_uavs, episode_slots=20)
        pr = make_problem(sc, SolverConfig(n=16, polling="matching", matching_classes=8,
                                           jit=False))
        zero = np.zeros((pr.steps, 16, 16))
        a = pr.ages.forward(policy_flow(pr, zero, zero).rho.reshape(pr.steps, -1), pr.a0,
                            pr.dt)
        pde = pr.ages.aoi_integral(a) / sc.horizon
        swarm = evaluate(make_heuristic("matching"), sc, 40, seed=0)
        gaps.append(pde / swarm.mean - 1.0)
    assert all(abs(b) < abs(a) for a, b in zip(gaps, gaps[1:], strict=False)), gaps
    assert abs(gaps[-1]) < 0.02, gaps
    slope = np.polyfit(np.log([5, 10, 20, 40]), np.log(np.abs(gaps)), 1)[0]
    assert slope < -1.0, (slope, gaps)


@pytest.mark.parametrize("sets, words", [
    (["solver.matching_temperature=-1"], "solver.matching_temperature = -1.0 is out of range"),
    (["solver.matching_temperature=nan"], "solver.matching_temperature = nan is out of range"),
    (["channel.threshold_db=60", "channel.tx_power_dbm=-50"], "no sensor is reachable"),
    (["initial_aoi_max=nan"], "initial_aoi_max = nan is out of range"),
])
def test_bad_matching_input_is_one_line_exit_2_nothing_written(tmp_path, capsys, sets, words):
    """The issue's degenerate assignments: a temperature out of range, no reachable sensor
    (J = 0 for the program), NaN ages: exit 2, one line naming the field, no output folder."""
    from mfg.cli import main as solve_main

    out = tmp_path / "bad"
    argv = [*TINY, "--set", "solver.polling=matching", "--no-figures", "--out", str(out)]
    assert solve_main(argv + [f"--set={s}" for s in sets]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err, err
    assert not out.exists()


def test_nan_ages_in_the_matching_model_are_refused():
    from mfg.runs.config import UserInputError

    pr = matching_problem()
    zero = np.zeros((pr.steps, pr.grid.size))
    with pytest.raises(UserInputError, match="NaN"):
        pr.ages.forward(zero, np.full_like(pr.a0, np.nan), pr.dt)


def test_backtracking_iteration_keeps_only_steps_that_lower_the_exploitability():
    """solver.method = 'backtracking' converges on the matching model to the adaptive
    iteration's equilibrium, and every trial it kept lowered the exploitability of the last
    kept flow by at least BACKTRACK_DECREASE of it (a rejected trial is followed by a shorter
    step from the kept one)."""
    from mfg.iteration_methods import ADAPTIVE_MIN_WEIGHT, BACKTRACK_DECREASE
    from mfg.nash import BestResponseIteration

    pr = matching_problem(method="backtracking")
    it = BestResponseIteration(pr)
    assert it.method.backtracks
    state, best = it.init_state(), np.inf
    for _ in range(8):
        theta = state.theta
        state = it.step(state)
        e = state.history[-1]["exploitability"]
        if e < (1.0 - BACKTRACK_DECREASE) * best:  # kept: the next step starts from it,
            best = e  # its weight doubled
            assert state.last.exploitability == e
            assert state.theta == (1.0 if len(state.history) == 1 else min(1.0, 2 * theta))
        else:  # rejected: back to the kept flow, half the weight
            assert state.last.exploitability == best
            assert state.theta == max(0.5 * theta, ADAPTIVE_MIN_WEIGHT)
    sol = solve_nash(pr)
    assert sol.converged
    ref = solve_nash(matching_problem())
    assert sol.metrics["social_cost"] == pytest.approx(ref.metrics["social_cost"], rel=1e-3)


def test_prediction_off_the_papers_scale_from_an_off_centre_depot():
    """A second scenario family, where links from the UAVs are far below one: hovering at a
    depot in a corner of normally laid-out sensors (I = 10, J = 50). Polls fail there, and the
    swarm re-polls the sensors whose polls failed (it sees the realised ages); the model's
    age bins hold that mixture. Measured while writing it (n = 12, 20 slots, 30 episodes):
    the PDE within 1% of the swarm, where one expected age per class (the model before the
    bins) was 1.235x at n = 16."""
    from rl.evaluate import evaluate
    from rl.methods import make_heuristic

    sc = Scenario(num_uavs=10, num_sensors=50, layout="normal", uav_start="depot",
                  depot_x=0.8, depot_y=0.3, depot_std=50.0, episode_slots=20)
    pr = make_problem(sc, SolverConfig(n=12, polling="matching", jit=False))
    zero = np.zeros((pr.steps, 12, 12))
    a = pr.ages.forward(policy_flow(pr, zero, zero).rho.reshape(pr.steps, -1), pr.a0, pr.dt)
    pde = pr.ages.aoi_integral(a) / sc.horizon
    swarm = evaluate(make_heuristic("matching"), sc, 30, seed=0)
    assert abs(pde / swarm.mean - 1.0) < 0.05, (pde, swarm.mean)


def test_c_transform_equals_the_full_scan():
    """The c-transform's pruned scan (sensors by falling link, undominated bins only) against
    the plain maximum over every (cell, sensor, bin), on random programs with ties, empty
    bins and zero prices."""
    from mfg.matching import c_transform, c_transform_full

    rng = np.random.default_rng(0)
    for trial in range(60):
        cells, sensors, bins = rng.integers(1, 40, size=3)
        P = rng.uniform(0.0, 1.0, (cells, sensors)) * (rng.uniform(size=(cells, sensors)) < 0.7)
        removable = np.maximum(rng.uniform(-5.0, 40.0, (sensors, bins)), 0.0)
        removable *= rng.uniform(size=(sensors, bins)) < 0.6
        if trial % 3 == 0:  # equal removable ages
            removable = np.round(removable / 5.0) * 5.0
        psi = rng.uniform(0.0, 30.0, (sensors, bins)) * (rng.uniform(size=(sensors, bins)) < 0.5)
        order = np.argsort(-P, axis=1, kind="stable").astype(np.int32)
        assert np.array_equal(c_transform(P, order, removable, psi),
                              c_transform_full(P, removable, psi))
