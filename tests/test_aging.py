"""The PDE's age step (slot-consistent, first order, exact discrete adjoint) and the polling
capacity in both halves: its range, the simulator's success rate, the PDE's refresh rate."""

import dataclasses

import numpy as np
import pytest

from compare.evaluation.consistency import fitted_slope
from mfg.aging import _slot_step, age_step, make_age_model
from mfg.grid import Grid
from mfg.nash import make_problem
from mfg.runs.config import UserInputError, describe, load
from mfg.solver_config import SolverConfig
from mfg.system.layouts import scenario_sensors
from mfg.system.scenario import Scenario
from rl.core import SwarmCore


def test_age_step_converges_to_the_ode_at_first_order():
    """da/dt = 1 - kappa a with kappa constant: a(T) = 1/kappa + (a0 - 1/kappa) e^{-kappa T}."""
    kappa, a0, T = 0.7, 10.0, 5.0
    exact = 1 / kappa + (a0 - 1 / kappa) * np.exp(-kappa * T)
    steps = np.array([10, 20, 40, 80, 160, 320])
    errors = []
    for n in steps:
        a = a0
        for _ in range(n):
            a = age_step(a, kappa, T / n)
        errors.append(abs(a - exact))
    assert fitted_slope(T / steps, np.array(errors)) == pytest.approx(1.0, abs=0.03)
    # its increment per unit time tends to the ODE's right-hand side as dt -> 0
    rate = [(age_step(a0, kappa, dt) - a0) / dt for dt in (1e-2, 1e-4, 1e-6)]
    assert abs(rate[-1] - (1 - kappa * a0)) < 1e-4
    assert abs(rate[-1] - (1 - kappa * a0)) < abs(rate[0] - (1 - kappa * a0)) / 1000


def test_age_step_is_the_mean_of_the_simulators_recurrence():
    """Refreshed in the slot with probability P = 1 - e^{-kappa dt}: A' = dt, else A + dt."""
    a, kappa, dt = np.array([0.5, 3.0, 40.0]), np.array([0.0, 0.2, 5.0]), 1.0
    refresh = 1 - np.exp(-kappa * dt)
    np.testing.assert_allclose(age_step(a, kappa, dt),
                               refresh * dt + (1 - refresh) * (a + dt), rtol=1e-14)


def test_step_partials_match_finite_differences_and_the_step():
    rng = np.random.default_rng(0)
    a, kappa, dt, eps = rng.uniform(1, 30, 8), rng.uniform(0, 2, 8), 0.5, 1e-6
    def step(a, kappa):  # one PDE step per slot: the exposure is kappa dt
        return _slot_step(a, kappa * dt, dt)

    value, d_a, d_x = step(a, kappa)
    np.testing.assert_array_equal(value, age_step(a, kappa, dt))
    fd_a = (step(a + eps, kappa)[0] - step(a - eps, kappa)[0]) / (2 * eps)
    fd_k = (step(a, kappa + eps)[0] - step(a, kappa - eps)[0]) / (2 * eps)
    np.testing.assert_allclose(d_a, fd_a, rtol=1e-8)
    np.testing.assert_allclose(dt * d_x, fd_k, rtol=1e-7)  # dPhi/dkappa = dt dPhi/dx
    assert _slot_step(np.array([5.0]), np.array([1e4]), 1.0)[0] == 1.0  # e^{-10^4} underflows


@pytest.mark.parametrize("value", [0.0, -0.1, 1.5])
def test_poll_capacity_outside_its_range_is_refused_in_one_line(value):
    with pytest.raises(UserInputError) as err:
        Scenario(poll_capacity=value)
    assert str(err.value) == f"poll_capacity = {value!r} is out of range: allowed [1e-06, 1]"
    with pytest.raises(UserInputError, match="poll_capacity"):
        load(Scenario, overrides=[f"poll_capacity={value}"])


def test_poll_capacity_is_documented_and_loads():
    rows = {key: text for key, _, text in describe(Scenario)}
    assert "Allowed: [1e-06, 1]" in rows["poll_capacity"]
    assert "Source: ours" in rows["poll_capacity"]
    assert load(Scenario, overrides=["poll_capacity=0.25"]).poll_capacity == 0.25


def test_simulator_success_rate_scales_with_poll_capacity_on_common_numbers():
    """UAVs hovering on a sensor (p_link(0) q(0) = p0): polls succeed w.p. c p0, and with the
    same seed every success at capacity c is a success at capacity 1 (one uniform draw)."""
    sc = Scenario(num_uavs=50, num_sensors=3, episode_slots=5, sigma=0.0)
    successes = {}
    for c in (1.0, 0.3):
        core = SwarmCore(dataclasses.replace(sc, poll_capacity=c), 400)
        core.reset(np.random.default_rng(7))
        core.state.pos[:] = core.sensors[0]
        zero = np.zeros((400, 50))
        successes[c] = np.stack([core.step(zero, zero, zero.astype(int)).success
                                 for _ in range(5)])
    p0 = float(core.p_link(np.array(0.0)))
    polls = successes[0.3].size
    for c, s in successes.items():
        sd = np.sqrt(c * p0 * (1 - c * p0) / polls)
        assert abs(s.mean() - c * p0) < 4 * sd + 1e-12, (c, s.mean(), c * p0)
    assert not np.any(successes[0.3] & ~successes[1.0])


def test_age_model_rate_and_gain_scale_with_poll_capacity():
    grid = Grid(8, 1000.0)
    rng = np.random.default_rng(3)
    rho = rng.uniform(0.5, 1.5, grid.size) / 1000.0**2
    a = rng.uniform(1.0, 40.0, size=(3, 5))
    models = {c: make_age_model(Scenario(num_sensors=5, poll_capacity=c), grid,
                                scenario_sensors(Scenario(num_sensors=5))) for c in (1.0, 0.2)}
    np.testing.assert_allclose(models[0.2].refresh_rate(rho, a[0]),
                               0.2 * models[1.0].refresh_rate(rho, a[0]), rtol=1e-14)
    np.testing.assert_allclose(models[0.2].gains(a, 1.0), 0.2 * models[1.0].gains(a, 1.0),
                               rtol=1e-14)
    np.testing.assert_allclose(models[0.2].polling_gain(a[0]),
                               0.2 * models[1.0].polling_gain(a[0]), rtol=1e-14)


def test_ages_change_at_slot_ends_only_and_do_not_depend_on_the_substeps():
    """A hovering swarm polls the same in every PDE step: its ages at the slot ends are the
    same for 1, 2 and 4 steps per slot (a per-step age step would not be), and constant
    within a slot, as in the simulator."""
    from mfg.nash import policy_flow

    ends = []
    for substeps in (1, 2, 4):
        pr = make_problem(Scenario(num_sensors=6, episode_slots=5, seed=2),
                          SolverConfig(n=8, substeps=substeps))
        zero = np.zeros((pr.steps, 8, 8))
        flow = policy_flow(pr, zero, zero)
        a = pr.ages.forward(flow.rho.reshape(pr.steps, -1), pr.a0, pr.dt)
        for q in range(1, substeps):
            np.testing.assert_array_equal(a[q::substeps][:5], a[0::substeps][:5])
        ends.append(a[::substeps])
    np.testing.assert_allclose(ends[1], ends[0], rtol=1e-12)
    np.testing.assert_allclose(ends[2], ends[0], rtol=1e-12)
