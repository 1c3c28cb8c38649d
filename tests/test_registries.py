"""Every registered transport scheme and iteration method works through the one solver loop:
a new registry entry is checked here without a test of its own name."""

import math

import numpy as np
import pytest

from mfg.iteration_methods import ITERATION_METHODS
from mfg.nash import (
    BestResponseIteration,
    IterState,
    evaluate,
    make_problem,
    nash_coupling,
    policy_flow,
)
from mfg.runs.config import UserInputError
from mfg.solver_config import SolverConfig
from mfg.system.scenario import Scenario
from mfg.transport import TRANSPORTS, transport_scheme

SCENARIO = Scenario(num_sensors=8, episode_slots=4, layout="normal", seed=2)


@pytest.mark.parametrize("name", list(TRANSPORTS))
def test_every_transport_gives_a_best_response_flow_of_mass_one(name):
    """One outer iteration's work with the scheme: the time step its descriptor asks for, a
    best response whose flow keeps the mass and m >= 0, and a non-negative exploitability."""
    scheme = TRANSPORTS[name]
    pr = make_problem(SCENARIO, SolverConfig(n=8, transport=name))
    courant = pr.dt * math.sqrt(2) * SCENARIO.v_max / pr.grid.h
    if scheme.courant_bounded:
        assert courant <= getattr(pr.config, scheme.courant_setting) + 1e-12
    else:
        assert pr.substeps == 1  # stable for any dt: one step per slot
    zero = np.zeros((pr.steps, 8, 8))
    ev = evaluate(pr, policy_flow(pr, zero, zero), nash_coupling)
    m = ev.best_response.m
    np.testing.assert_allclose(m.sum(axis=(1, 2)) * pr.grid.h**2, 1.0, atol=1e-10)
    assert m.min() >= -1e-14 and ev.exploitability >= -1e-12 * abs(ev.value)
    assert (ev.best_response.vx is not None) == scheme.population_dependent


def test_an_unknown_transport_names_the_registered_ones():
    with pytest.raises(UserInputError, match="transport = 'upwind' is not allowed: expected"
                                             " one of implicit, explicit, muscl"):
        transport_scheme("upwind")


@pytest.mark.parametrize("name", list(ITERATION_METHODS))
def test_every_iteration_method_moves_by_a_weight_in_zero_one(name):
    """Two outer iterations with the method: each weight is in (0, 1], and the second
    population is nearer its best response's flow than the hovering start was."""
    pr = make_problem(SCENARIO, SolverConfig(n=8, method=name))
    it = BestResponseIteration(pr)
    assert it.name == name
    state = it.init_state()
    weights = []
    for _ in range(2):
        state = it.step(state)
        weights.append(it.method.weight(IterState(state.k - 1, state.flow,
                                                  history=list(state.history)), pr.config))
    assert all(0.0 < w <= 1.0 for w in weights)
    h = state.history
    assert h[1]["fpk_residual"] < h[0]["fpk_residual"]
