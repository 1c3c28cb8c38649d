"""Cooperative optimum: adjoint gradient, optimality system vs full NLP, and coop <= Nash."""

import numpy as np
import pytest

from mfg import cooperative as coop
from mfg.nash import make_problem, solve_nash
from mfg.runs.config import UserInputError
from mfg.solver_config import SolverConfig
from mfg.system.scenario import Scenario


def proportional(**settings) -> SolverConfig:
    """The paper's continuum polling rule, which these tests are about (the cooperative solvers
    take only it; the solver's default is the matching model)."""
    return SolverConfig(polling="proportional", **settings)


COARSE = Scenario(num_sensors=8, episode_slots=5, layout="normal", seed=1, uav_start="depot")


@pytest.fixture(scope="module")
def coarse():
    pr = make_problem(COARSE, proportional(n=5, rtol=1e-6, max_iter=500))
    return pr, solve_nash(pr), coop.solve_cooperative_optimality(pr)


@pytest.mark.parametrize("tau, sampling_rate, spread, substeps, capacity", [
    (1.0, 0.0, 0.0, 0, 1.0), (0.3, 0.0, 0.0, 0, 1.0), (1.0, 0.0, 0.0, 0, 0.3),
    (1.0, 0.3, 0.0, 0, 1.0), (0.3, 0.3, 1.0, 3, 1.0)])
def test_age_adjoint_matches_finite_differences(tau, sampling_rate, spread, substeps, capacity):
    pr = make_problem(Scenario(num_sensors=6, episode_slots=4, seed=2, poll_capacity=capacity,
                               sampling_rate=sampling_rate, sampling_rate_spread=spread),
                      proportional(n=6, polling_temperature=tau, substeps=substeps))
    rng = np.random.default_rng(0)
    K, N = pr.steps, pr.grid.size
    rho = rng.uniform(0.2, 1.0, size=(K, N)) / pr.scenario.area**2
    a0 = rng.uniform(1.0, 30.0, size=6)

    def S(r):
        return pr.ages.aoi_integral(pr.ages.forward(r, a0, pr.dt))

    G = pr.ages.adjoint(rho, pr.ages.forward(rho, a0, pr.dt), pr.dt)
    d = rng.normal(size=(K, N)) * rho
    eps = 1e-4
    fd = (S(rho + eps * d) - S(rho - eps * d)) / (2 * eps)
    assert np.sum(G * d) == pytest.approx(fd, rel=1e-7)
    assert G.max() <= 0.0  # more polling never makes the AoI worse


def test_cooperative_not_worse_than_nash(coarse):
    _, nash, co = coarse
    assert nash.converged and co.converged
    assert co.metrics["objective"] <= nash.metrics["objective"] * (1 + 1e-12)
    gaps = np.array([r["exploitability"] for r in co.history])
    assert np.all(gaps >= 0.0)


def test_full_nlp_agrees_with_optimality_system(coarse):
    pr, _, co = coarse
    _check_nlp_against(pr, co)


def test_full_nlp_agrees_with_optimality_system_with_explicit_transport():
    pr = make_problem(COARSE, proportional(n=5, rtol=1e-6, max_iter=500, transport="explicit"))
    _check_nlp_against(pr, coop.solve_cooperative_optimality(pr))


def test_full_nlp_agrees_with_optimality_system_with_poisson_sampling():
    import dataclasses

    pr = make_problem(dataclasses.replace(COARSE, sampling_rate=0.5, sampling_rate_spread=1.0),
                      proportional(n=5, rtol=1e-6, max_iter=500))
    _check_nlp_against(pr, coop.solve_cooperative_optimality(pr))


def test_full_nlp_agrees_with_optimality_system_with_softmax_polling():
    pr = make_problem(COARSE, proportional(n=5, rtol=1e-6, max_iter=500, polling_temperature=0.5))
    _check_nlp_against(pr, coop.solve_cooperative_optimality(pr))


def _check_nlp_against(pr, co):
    assert co.converged
    metrics, m, a = coop.solve_cooperative_nlp(pr, co)
    assert metrics["return_status"] == "Solve_Succeeded"
    # the NLP optimises over a superset of the optimality system's policies
    assert metrics["objective"] <= co.metrics["objective"] * (1 + 1e-8)
    assert metrics["objective"] == pytest.approx(co.metrics["objective"], rel=1e-6)
    assert np.max(np.abs(m.sum(axis=(1, 2)) * pr.grid.h**2 - 1.0)) < 1e-8
    builds = coop._build_nlp.cache_info().misses
    coop.solve_cooperative_nlp(pr, co)  # same shape: reuses the built solver
    assert coop._build_nlp.cache_info().misses == builds


def test_nlp_refuses_fine_grids():
    pr = make_problem(COARSE, proportional(n=12))
    with pytest.raises(UserInputError, match="nlp_max_n"):
        coop.solve_cooperative_nlp(pr, None)


def test_nlp_refuses_several_steps_per_slot():
    pr = make_problem(COARSE, proportional(n=5, substeps=2))
    with pytest.raises(UserInputError, match="one PDE step per slot"):
        coop.solve_cooperative_nlp(pr, None)
