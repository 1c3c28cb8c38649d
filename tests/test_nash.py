"""Nash equilibrium: exploitability is exact, non-negative and decreases to the tolerance;
the discrete system is adjoint-consistent; two iterations agree; failures are reported."""

import numpy as np
import pytest

from mfg import hamiltonian
from mfg.nash import flow_cost, make_problem, nash_coupling, policy_flow, social_metrics, solve_nash
from mfg.solver_config import SolverConfig
from mfg.system.scenario import Scenario


def proportional(**settings) -> SolverConfig:
    """The paper's continuum polling rule, which these tests are about (the cooperative solvers
    take only it; the solver's default is the matching model)."""
    return SolverConfig(polling="proportional", **settings)


SCENARIO = Scenario(num_sensors=20, episode_slots=12, layout="normal", seed=4)


def problem(**kw):
    return make_problem(SCENARIO, proportional(n=kw.pop("n", 16), **kw))


@pytest.fixture(scope="module")
def damped():
    return solve_nash(problem(method="damped", damping=0.5, rtol=1e-6))


def test_exploitability_non_negative_and_decreasing_to_tolerance(damped):
    e = np.array([r["exploitability"] for r in damped.history])
    assert damped.converged
    assert np.all(e >= 0.0)
    assert np.all(np.diff(e) < 0.0)
    assert e[-1] <= 1e-6 * e[0]
    # the returned pure policy is its own best response: zero up to the round-off of the
    # difference of two costs of order one
    assert -1e-12 <= damped.exploitability <= 1e-6 * e[0]


def test_invariants_every_iteration(damped):
    assert max(r["mass_error"] for r in damped.history) < 1e-12
    assert min(r["min_density"] for r in damped.history) >= 0.0
    masses = damped.flow.m.sum(axis=(1, 2)) * (SCENARIO.area / 16) ** 2
    assert np.max(np.abs(masses - 1.0)) < 1e-12


def test_discrete_duality_value_equals_forward_cost_of_best_response():
    """<m0, u*> h^2 (backward) == the best response's cost summed along its FPK flow
    (forward): true to round-off only if the HJB is the exact adjoint of the FPK."""
    pr = problem()
    zero = np.zeros((pr.steps, 16, 16))
    cp = nash_coupling(pr, policy_flow(pr, zero, zero))
    u, vx, vy = pr.hjb.solve(cp.c, cp.f)
    value = float(np.sum(pr.m0 * u[0]) * pr.grid.h**2)
    forward = flow_cost(pr, cp, policy_flow(pr, vx, vy))
    assert abs(forward - value) < 1e-12 * abs(value)
    # and no other policy does better against the same coupling (u* is the best response)
    rng = np.random.default_rng(0)
    for scale in (0.5, 2.0):
        wx = np.clip(vx + rng.normal(0, scale, vx.shape), -10, 10)
        wy = np.clip(vy + rng.normal(0, scale, vy.shape), -10, 10)
        assert flow_cost(pr, cp, policy_flow(pr, wx, wy)) > value


def test_fictitious_play_and_damped_fixed_point_agree(damped):
    fp = solve_nash(problem(method="fictitious", rtol=1e-2, max_iter=400))
    assert fp.converged
    e = np.array([r["exploitability"] for r in fp.history])
    assert np.all(e >= 0.0) and e[-1] < e[0]
    assert fp.metrics["social_cost"] == pytest.approx(damped.metrics["social_cost"], rel=1e-3)
    assert np.max(np.abs(fp.u[0] - damped.u[0])) < 1e-2 * np.max(np.abs(damped.u[0]))


def test_equilibrium_beats_hovering_and_moves_towards_sensors(damped):
    pr = problem()
    zero = np.zeros((pr.steps, 16, 16))
    hover = social_metrics(pr, policy_flow(pr, zero, zero))
    assert damped.metrics["social_cost"] < hover["social_cost"]
    # u is a cost-to-go of removing AoI: negative, lowest near the sensors' centre
    assert damped.u[0].max() < 0.0
    speed = np.hypot(damped.vx, damped.vy)
    assert speed.max() <= SCENARIO.v_max * (1 + 1e-12)


def test_non_convergence_reported_plainly():
    sol = solve_nash(problem(max_iter=2, rtol=1e-9, method="fictitious"))
    assert not sol.converged
    assert "NOT converged after 2 iterations" in sol.message


def test_casadi_built_once_for_all_iterations():
    hamiltonian.hamiltonian_function()
    hamiltonian.grid_kernel()
    before = (hamiltonian.hamiltonian_function.cache_info().misses,
              hamiltonian.grid_kernel.cache_info().misses)
    sol = solve_nash(problem(max_iter=5, rtol=0.0, method="damped"))
    assert sol.iterations == 5
    assert (hamiltonian.hamiltonian_function.cache_info().misses,
            hamiltonian.grid_kernel.cache_info().misses) == before


def test_adaptive_best_response_is_faster_and_agrees(damped):
    fast = solve_nash(problem(method="adaptive", rtol=1e-6))
    assert fast.converged and fast.iterations < damped.iterations
    e = np.array([r["exploitability"] for r in fast.history])
    assert np.all(e >= 0.0)
    assert fast.metrics["social_cost"] == pytest.approx(damped.metrics["social_cost"], rel=1e-6)
    assert np.max(np.abs(fast.u[0] - damped.u[0])) < 1e-4 * np.max(np.abs(damped.u[0]))


@pytest.mark.parametrize("tau", [1.0, 0.25])
def test_polling_rule_against_an_explicit_softmax(tau):
    """g and kappa from the factored formulas == the rule written out with pi explicit."""
    from scipy.special import softmax

    pr = make_problem(SCENARIO, proportional(n=8, polling_temperature=tau))
    ages = pr.ages
    rng = np.random.default_rng(1)
    a = rng.uniform(1.0, 40.0, ages.num_sensors)
    rho = rng.random(ages.P.shape[0]) / SCENARIO.area**2
    pi = softmax(np.log(a[None, :] * ages.P) / tau, axis=1)
    assert np.allclose(pi.sum(axis=1), 1.0)
    g = np.sum(pi * ages.P * a[None, :], axis=1)
    kappa = SCENARIO.num_uavs / SCENARIO.slot * np.sum(
        pr.grid.h**2 * rho[:, None] * ages.P * pi, axis=0)
    assert np.allclose(ages.polling_gain(a), g, rtol=1e-12, atol=0)
    assert np.allclose(ages.refresh_rate(rho, a), kappa, rtol=1e-12, atol=0)


def test_adaptive_weight_halves_when_exploitability_grows():
    from mfg.iteration_methods import ADAPTIVE_MIN_WEIGHT
    from mfg.nash import BestResponseIteration, IterState

    it = BestResponseIteration(problem(n=8, method="adaptive"))
    state = IterState(0, None)
    for e, expected in [(1.0, 1.0), (0.5, 1.0), (0.8, 0.5), (0.9, 0.25), (0.1, 0.25)]:
        state.history.append({"exploitability": e})
        assert it.weight(state) == expected
    for _ in range(20):
        state.history.append({"exploitability": state.history[-1]["exploitability"] * 2})
        it.weight(state)
    assert state.theta == ADAPTIVE_MIN_WEIGHT


# ---- a genuinely coupled loop with a (semi-)closed form: LQ MFG coupled through the mean ----
LQ_Q, LQ_GAMMA, LQ_T, LQ_SIGMA, LQ_MU = 16.0, 10.0, 2.5, 0.2828427124746190, 0.5
LQ_Y0 = np.array([0.12, -0.08])


def lq_reference(t, gamma=LQ_GAMMA):
    """Cost |v|^2/2 + q|y|^2/2 + gamma y.ybar(t) (y = x - mu, ybar the population mean):
    u = alpha|y|^2/2 + beta.y + const with alpha = sqrt(q) tanh(sqrt(q)(T - t)),
    beta' = alpha beta - gamma ybar, beta(T) = 0, and ybar' = -(alpha ybar + beta),
    ybar(0) = y0: a linear two-point problem, solved by superposition to 1e-12."""
    sq = np.sqrt(LQ_Q)

    def alpha(s):
        return sq * np.tanh(sq * (LQ_T - s))

    def rhs(s, z):
        return [-alpha(s) * z[0] - z[1], alpha(s) * z[1] - gamma * z[0]]

    ybar, beta = [], []
    with np.errstate(under="ignore"):  # scipy's RK45 takes nextafter(0.0): a denormal
        for y0 in LQ_Y0:
            _lq_shoot(rhs, y0, t, ybar, beta)
    return np.stack(ybar, -1), np.stack(beta, -1), alpha(t)


def _lq_shoot(rhs, y0, t, ybar, beta):
    """One coordinate: beta(T) is affine in beta(0), so two shots give the right beta(0)."""
    from scipy.integrate import solve_ivp

    ends = [solve_ivp(rhs, (0, LQ_T), [y0, b0], rtol=1e-12, atol=1e-14).y[1, -1]
            for b0 in (0.0, 1.0)]
    b0 = -ends[0] / (ends[1] - ends[0])
    sol = solve_ivp(rhs, (0, LQ_T), [y0, b0], rtol=1e-12, atol=1e-14, dense_output=True)
    ybar.append(sol.sol(t)[0])
    beta.append(sol.sol(t)[1])


def lq_coupled_errors(n, transport="explicit"):
    """Run the Nash machinery (adaptive best responses, HJB, FPK, flows) with the LQ coupling;
    return the max error of the mean trajectory, the m-weighted velocity error at T/2.

    Both transports take the explicit scheme's automatic steps (dt proportional to h), so
    that the first-order time error shrinks with the grid."""
    import dataclasses

    from mfg.iteration_methods import ITERATION_METHODS
    from mfg.nash import BestResponseIteration, Coupling, time_step

    sc = Scenario(area=1.0, num_sensors=1, v_max=1.5, sigma=LQ_SIGMA, slot=LQ_T / 40,
                  episode_slots=40, depot_x=0.5, depot_y=0.5)
    substeps = time_step(sc, proportional(n=n, transport="explicit"), 1.0 / n)[1]
    pr = make_problem(sc, proportional(n=n, transport=transport, substeps=substeps))
    g = pr.grid
    X, Y = g.centres
    m0 = g.cell_average(lambda x, y: np.exp(
        -((x - LQ_MU - LQ_Y0[0]) ** 2 + (y - LQ_MU - LQ_Y0[1]) ** 2) / 0.02))
    pr = dataclasses.replace(pr, m0=m0 / (m0.sum() * g.h**2))

    def means(m):
        h2 = g.h**2
        return (np.einsum("kij,ij->k", m, X) * h2 - LQ_MU,
                np.einsum("kij,ij->k", m, Y) * h2 - LQ_MU)

    def coupling(problem, flow):
        mx, my = means(problem.acting(flow.m))
        f = (0.5 * LQ_Q * ((X - LQ_MU) ** 2 + (Y - LQ_MU) ** 2)[None]
             + LQ_GAMMA * ((X - LQ_MU)[None] * mx[:, None, None]
                           + (Y - LQ_MU)[None] * my[:, None, None]))
        return Coupling(None, np.ones_like(f), f)

    it = BestResponseIteration(pr, coupling, ITERATION_METHODS["adaptive"])
    state = it.init_state()
    while state.k < 40 and (not state.history
                            or state.history[-1]["relative_exploitability"] > 1e-6):
        state = it.step(state)
    e = np.array([r["exploitability"] for r in state.history])
    assert np.all(e >= 0) and e[-1] <= 1e-6 * e[0]  # the coupled loop converged
    m = state.last.best_response.m
    ybar, beta, alpha = lq_reference(pr.times)
    mx, my = means(m)
    err_mean = np.max(np.hypot(mx - ybar[:, 0], my - ybar[:, 1]))
    k = pr.steps // 2
    vx = -(alpha[k] * (X - LQ_MU) + beta[k, 0])
    vy = -(alpha[k] * (Y - LQ_MU) + beta[k, 1])
    err_v = np.sum(np.hypot(state.last.vx[k] - vx, state.last.vy[k] - vy) * m[k]) * g.h**2
    return err_mean, err_v


# implicit: ~60 s on the 2-core machine (Gauss-Seidel sweeps on a diffusion-dominated case)
@pytest.mark.parametrize("transport", ["explicit",
                                       pytest.param("implicit", marks=pytest.mark.slow)])
def test_coupled_lq_mfg_first_order(transport):
    grids = (16, 32, 64)
    errs = np.array([lq_coupled_errors(n, transport) for n in grids])
    orders = [np.polyfit(np.log(1.0 / np.array(grids)), np.log(errs[:, i]), 1)[0]
              for i in range(2)]
    t = np.linspace(0, LQ_T, 200)
    effect = np.max(np.abs(lq_reference(t)[0] - lq_reference(t, gamma=0.0)[0]))
    print("coupled LQ errors", errs.tolist(), "orders", orders, "coupling effect", effect)
    assert all(abs(o - 1.0) < 0.2 for o in orders), orders
    assert effect > 4 * errs[-1, 0]  # the coupling moves the mean well beyond the error


def test_a_start_that_is_already_an_equilibrium_is_reported_as_round_off():
    """On a 1 m field every UAV reaches every sensor: hovering is optimal, the first
    exploitability is round-off (even slightly negative), and the relative one stays finite."""
    sol = solve_nash(make_problem(Scenario(area=1.0, num_sensors=5, episode_slots=5),
                                  proportional(n=8)))
    assert sol.converged and sol.iterations == 1
    assert "already an equilibrium to round-off" in sol.message
    assert abs(sol.history[0]["relative_exploitability"]) <= 1.0



def test_a_run_stopped_at_round_off_says_so():
    """One slot: the exploitability reaches the round-off level while still above rtol of the
    first; the run converges and says it converged to round-off, not to rtol."""
    sol = solve_nash(make_problem(Scenario(episode_slots=1), SolverConfig()))  # matching model
    last = sol.history[-1]
    assert sol.converged and last["relative_exploitability"] > 1e-3
    assert "converged in" in sol.message and "to round-off" in sol.message

# ---- a coupling that jumps with the population: the iteration stalls, and says so ----
def test_stall_projection_is_geometric_and_gives_up_without_progress():
    from mfg.nash import iterations_to_tolerance

    assert iterations_to_tolerance(1.0, 0.5, 50, 0.125) == pytest.approx(100.0)
    assert iterations_to_tolerance(1.0, 0.1, 50, 0.2) == 0.0
    assert iterations_to_tolerance(1.0, 1.0, 50, 0.5) == float("inf")


def test_matching_iteration_that_stalls_stops_early_and_says_why():
    """50 UAVs on 20 sensors (2000 m): the assignment program's prices, so the UAVs' gains,
    jump with the population (a step of 1e-3 towards the best response moves them by a few %
    of the largest gain), and the iteration crawls at a few 1e-3 of its first exploitability,
    above rtol = 1e-3 (the n = 32 solve ran all 300 iterations to 0.0034 of the first). It
    stops once its best, at its rate over the last STALL_WINDOW iterations, cannot reach the
    tolerance by max_iter: NOT converged, saying how far it got."""
    from mfg.nash import STALL_WINDOW, evaluate
    from mfg.population import mix_populations

    pr = make_problem(Scenario(num_uavs=50, num_sensors=20, area=2000.0),
                      SolverConfig(n=16, max_iter=100))
    sol = solve_nash(pr)
    e = np.array([r["exploitability"] for r in sol.history])
    assert not sol.converged and sol.stalled
    assert STALL_WINDOW < sol.iterations < 100
    assert f"NOT converged, stalled after {sol.iterations} iterations" in sol.message
    assert "rtol = 0.001 by max_iter = 100" in sol.message
    assert e.min() > 1e-3 * e[0]  # the plateau: never within the tolerance
    # the cause: along the segment towards the best response the gains are piecewise smooth
    # and jump (measured: changes of 3e-6 to 2e-5 of the largest gain between neighbouring
    # steps, and jumps of 3.7-4.9%)
    ev = evaluate(pr, sol.flow, nash_coupling)
    gains = [evaluate(pr, mix_populations(pr, sol.flow, ev.best_response, t),
                      nash_coupling).coupling.f for t in np.geomspace(1e-4, 1 / 64, 8)]
    change = np.array([np.max(np.abs(b - a)) for a, b in zip(gains[:-1], gains[1:],
                                                             strict=True)])
    change /= np.max(np.abs(ev.coupling.f))
    assert change.max() > 0.01 and change.min() < 1e-4
