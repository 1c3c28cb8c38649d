"""Muscl transport: second-order convergence against exact Gaussians, positivity and mass at
extreme Peclet and Courant numbers, the frozen-factor step as a Markov chain, and its HJB as
the exact adjoint (linearisation, finite differences, duality)."""

import numpy as np
import pytest

from mfg import hjb, muscl
from mfg.fpk import make_fpk, solve_fpk
from mfg.grid import Grid
from mfg.nash import flow_cost, make_problem, nash_coupling, policy_flow
from mfg.runs.config import UserInputError
from mfg.solver_config import SolverConfig
from mfg.system.scenario import Scenario

L, NU, S0, T_END = 1000.0, 2.0, 40.0, 40.0
X0 = np.array([400.0, 400.0])


def gaussian(mean, var):
    def density(x, y):
        with np.errstate(under="ignore"):  # the far tails are exactly zero
            return np.exp(-((x - mean[0]) ** 2 + (y - mean[1]) ** 2) / (2 * var)) / (
                2 * np.pi * var)
    return density


def l1_error(n: int, field, exact, nu: float = NU, courant: float = 0.5,
             transport: str = "muscl") -> tuple[float, np.ndarray]:
    """L1 error against exact cell averages at T_END; dt at the given Courant number."""
    g = Grid(n, L)
    vx1, vy1 = field(*g.centres)
    steps = int(np.ceil(T_END / (courant * g.h / np.max(np.abs(vx1) + np.abs(vy1)))))
    with np.errstate(under="ignore"):
        m0 = g.cell_average(gaussian(X0, S0**2))
        reference = g.cell_average(exact)
    m = solve_fpk(m0 / (m0.sum() * g.h**2), np.broadcast_to(vx1, (steps, n, n)),
                  np.broadcast_to(vy1, (steps, n, n)), length=L, sigma=np.sqrt(2 * nu),
                  dt=T_END / steps, transport=transport)
    return float(np.abs(m[-1] - reference).sum() * g.h**2), m


def fitted_order(errors, grids) -> float:
    return float(np.polyfit(np.log(1.0 / np.array(grids)), np.log(errors), 1)[0])


def translating(v):
    return (lambda x, y: (np.full_like(x, v[0]), np.full_like(x, v[1])),
            gaussian(X0 + v * T_END, S0**2 + 2 * NU * T_END))


def test_translating_gaussian_second_order():
    """v = (4, 3) m/s, nu = 2 m^2/s (issue 12's case): measured L1 0.252, 0.0771, 0.0167
    at n = 32, 64, 128 (slope 1.96); the donor cell needs n ~ 724 for 0.05."""
    field, exact = translating(np.array([4.0, 3.0]))
    grids = (32, 64, 128)
    errs = [l1_error(n, field, exact)[0] for n in grids]
    print("translating Gaussian L1", errs, fitted_order(errs, grids))
    assert fitted_order(errs, grids) >= 1.7
    assert errs[-1] <= 0.03


def test_ornstein_uhlenbeck_gaussian_second_order():
    """Drift -theta (x - mu): div v != 0 and a stagnation point at the density's centre
    (the flux factors are clipped there, as at any extremum). Measured L1 0.192, 0.0522,
    0.0125 at n = 32, 64, 128 (slope 1.97)."""
    theta, mu = 0.01, np.array([500.0, 500.0])
    e = np.exp(-theta * T_END)
    exact = gaussian(mu + (X0 - mu) * e, S0**2 * e**2 + NU * (1 - e**2) / theta)
    field = lambda x, y: (-theta * (x - mu[0]), -theta * (y - mu[1]))  # noqa: E731
    grids = (32, 64, 128)
    errs = [l1_error(n, field, exact)[0] for n in grids]
    print("OU Gaussian L1", errs, fitted_order(errs, grids))
    assert fitted_order(errs, grids) >= 1.7


def test_uav_regime_peclet_117_positive_and_accurate():
    """|v| = 7.5 m/s, nu = 0.5 (cell Peclet ~ 117 at n = 128): L1 <= 0.05 and m >= 0."""
    field, _ = translating(np.array([6.0, 4.5]))
    exact = gaussian(X0 + np.array([6.0, 4.5]) * T_END, S0**2 + 2 * 0.5 * T_END)
    err, m = l1_error(128, field, exact, nu=0.5)
    assert err <= 0.05
    assert m.min() >= 0.0


@pytest.mark.parametrize("sigma", [0.0, 0.7, 40.0])  # Peclet infinite, moderate, diffusion-led
def test_mass_and_positivity_for_rough_fields_at_courant_one(sigma):
    rng = np.random.default_rng(3)
    g = Grid(24, 50.0)
    vx = rng.normal(0, 4, size=(30, 24, 24))
    vy = rng.normal(0, 4, size=(30, 24, 24))
    dt = g.h / np.max(np.abs(vx) + np.abs(vy))  # Courant number exactly 1
    m0 = rng.random((24, 24)) * (rng.random((24, 24)) < 0.3)  # rough, with empty cells
    m0 /= m0.sum() * g.h**2
    m = solve_fpk(m0, vx, vy, length=50.0, sigma=sigma, dt=dt, transport="muscl")
    masses = m.sum(axis=(1, 2)) * g.h**2
    assert np.max(np.abs(masses - 1.0)) < 1e-12
    assert m.min() >= 0.0


def test_time_step_above_the_courant_bound_refused():
    m0 = np.full((8, 8), 1.0 / 64.0)
    v = np.full((2, 8, 8), 2.0)
    with pytest.raises(UserInputError, match=r"dt <= 0\.25"):
        solve_fpk(m0, v, v, length=8.0, sigma=1.0, dt=0.3, transport="muscl")


def frozen_step_matrix(g: Grid, coef: np.ndarray, d: float) -> np.ndarray:
    """The matrix of m -> E T m, column by column."""
    cols = []
    for i in range(g.size):
        e = np.zeros(g.size)
        e[i] = 1.0
        cols.append(muscl.diffuse(muscl.transport(e.reshape(g.n, g.n), coef), d).ravel())
    return np.array(cols).T


def random_population(n=9, seed=0, v_max=15.0, courant=0.5):
    """A rough population (empty cells, random velocities |v| <= v_max) and the dt at which
    the game's Courant number sqrt(2) v_max dt / h is ``courant``."""
    rng = np.random.default_rng(seed)
    g = Grid(n, 100.0)
    dt = courant * g.h / (np.sqrt(2) * v_max)
    m = rng.random((n, n)) * (rng.random((n, n)) < 0.7)
    angle, speed = rng.uniform(0, 2 * np.pi, (1, n, n)), rng.uniform(0, v_max, (n, n))
    return g, dt, m / (m.sum() * g.h**2), speed * np.cos(angle[0]), speed * np.sin(angle[0])


@pytest.mark.parametrize("courant", [0.3, 0.5, 0.8, 1.0])
def test_frozen_step_is_a_markov_chain_for_every_admissible_control(courant):
    """Factors from a random population; any agent velocity with |v| <= v_max: the step's
    matrix is non-negative with columns summing to one (up to the game's Courant bound 1)."""
    v_max = 15.0
    g, dt, m, vx, vy = random_population(v_max=v_max, courant=courant)
    g_max = muscl.factor_bound(np.sqrt(2) * v_max * dt / g.h)
    factors = muscl.flux_factors(m, vx, vy, dt, g.h, g_max,
                                 muscl.regularisation_speed(v_max, g.n))
    assert factors.min() < 0.9 and factors.max() <= g_max
    if courant < 1.0:
        assert factors.max() > 1.1  # the limiter adds antidiffusion
    rng = np.random.default_rng(1)
    for _ in range(5):
        angle = rng.uniform(0, 2 * np.pi, (g.n, g.n))
        ax, ay = v_max * np.cos(angle), v_max * np.sin(angle)  # on the speed bound
        coef = muscl.transport_coefficients(ax, ay, dt / g.h, factors)
        P = frozen_step_matrix(g, coef, 0.2)
        assert P.min() >= 0.0
        assert np.max(np.abs(P.sum(axis=0) - 1.0)) < 1e-14


def test_population_step_equals_the_frozen_step_of_its_own_flow():
    """The nonlinear step of a policy == the linear step with the factors of its own flow:
    the population is a Markov chain of the game it defines (so its cost is a value)."""
    g, dt, m, vx, vy = random_population(seed=2)
    fpk = make_fpk(g, 1.0, dt, "muscl", v_max=15.0)
    VX, VY = np.stack([vx, 0.5 * vx, vy]), np.stack([vy, -vy, vx])
    own = fpk(m, VX, VY)
    frozen = fpk(m, VX, VY, population=(own[:-1], VX, VY))
    assert np.array_equal(own, frozen)


@pytest.mark.parametrize("sigma", [1.0, 40.0])  # explicit (d <= 1/4) and backward Euler diffusion
def test_compiled_step_equals_the_step_composed_of_its_parts(sigma):
    """muscl.Stepper (one compiled call, buffers reused) gives bit for bit what flux_factors,
    transport_coefficients, transport and the diffusion give one after the other, for the
    population's own step and for a deviating agent's step under the population's factors."""
    g, dt, m, vx, vy = random_population(n=11, seed=3)
    nu, v_max = 0.5 * sigma * sigma, 15.0
    g_max = muscl.factor_bound(np.sqrt(2) * v_max * dt / g.h)
    reg = muscl.regularisation_speed(v_max, g.n)
    step = muscl.Stepper(g.n, g.h, dt, nu, g_max, reg)
    assert (step.implicit is None) == (dt * nu / g.h**2 <= muscl.MAX_DIFFUSION_NUMBER)
    diffusion = muscl.make_diffusion(g.n, g.h, dt, nu)
    rng = np.random.default_rng(7)
    ax, ay = rng.uniform(-10, 10, (2, g.n, g.n))
    agent = rng.random((g.n, g.n))
    for own, (mk, uk, wk) in ((True, (m, vx, vy)), (False, (agent, ax, ay))):
        factors = muscl.flux_factors(m, vx, vy, dt, g.h, g_max, reg)
        coef = muscl.transport_coefficients(uk, wk, dt / g.h, factors)
        expected = diffusion(muscl.transport(mk, coef))
        out = np.empty((g.n, g.n))
        step(mk, uk, wk, out, None if own else (m, vx, vy))
        assert np.array_equal(out, expected)


def muscl_step_case(seed=4):
    g, dt, m, vx, vy = random_population(n=12, seed=seed)
    rng = np.random.default_rng(seed + 1)
    solver = hjb.make_hjb(g, sigma=2.0, dt=dt, v_max=15.0, transport="muscl")
    factors = solver.population_factors((m[None], vx[None], vy[None]), 0)
    u_next = rng.normal(0.0, 50.0, size=(g.n, g.n))
    c = rng.uniform(0.01, 0.2, size=(g.n, g.n))
    f = rng.normal(size=(g.n, g.n))
    return g, dt, solver, factors, u_next, c, f


def test_muscl_hjb_linearisation_is_transpose_of_the_frozen_fpk_step():
    """d u^k / d u^{k+1} == (E T(v*; G))^T: finite differences of the nonlinear step, the
    linearisation assembled from CasADi's dH/dp, and the duality pairing."""
    g, dt, solver, factors, u_next, c, f = muscl_step_case()
    r = solver.step(u_next, c, f, factors)
    assert np.max(np.hypot(r.vx, r.vy)) > 0.99 * 15.0  # the speed bound is active somewhere
    coef = muscl.transport_coefficients(r.vx, r.vy, dt / g.h, factors)
    P = frozen_step_matrix(g, coef, dt * solver.nu / g.h**2)
    L = solver.linearisation(r.jac)  # I + dt sum dH/dp D: the transport part, T^T
    E = frozen_step_matrix(g, np.zeros((4, g.n, g.n)), dt * solver.nu / g.h**2)
    assert np.max(np.abs(L.toarray() @ E - P.T)) < 1e-13
    e = np.random.default_rng(5).normal(size=(g.n, g.n))
    eps = 1e-6
    fd = (solver.step(u_next + eps * e, c, f, factors).u
          - solver.step(u_next - eps * e, c, f, factors).u) / (2 * eps)
    assert np.max(np.abs(fd.ravel() - P.T @ e.ravel())) < 1e-6 * np.max(np.abs(e))
    # u^k = dt l(v*) + P^T u^{k+1} exactly: the value of the returned policy
    running = 0.5 * c * (r.vx**2 + r.vy**2) + f
    assert np.max(np.abs(r.u.ravel() - (dt * running.ravel() + P.T @ u_next.ravel()))) < 1e-11


def test_muscl_hjb_step_is_the_minimum_over_policies():
    """No other admissible velocity field gives a lower one-step value (cell by cell)."""
    g, dt, solver, factors, u_next, c, f = muscl_step_case(seed=6)
    r = solver.step(u_next, c, f, factors)
    d = dt * solver.nu / g.h**2
    w = muscl.diffuse(u_next, d)
    rng = np.random.default_rng(7)
    for _ in range(20):
        angle = rng.uniform(0, 2 * np.pi, (g.n, g.n))
        speed = 15.0 * np.sqrt(rng.random((g.n, g.n)))
        ax, ay = speed * np.cos(angle), speed * np.sin(angle)
        coef = muscl.transport_coefficients(ax, ay, dt / g.h, factors)
        other = dt * (0.5 * c * (ax**2 + ay**2) + f) + muscl.transport_adjoint(w, coef)
        assert np.all(other >= r.u - 1e-9)


SCENARIO = Scenario(num_sensors=20, episode_slots=12, layout="normal", seed=4)


def test_discrete_duality_value_equals_forward_cost_of_best_response():
    """<m0, u*> h^2 == the best response's cost along its flow in the population's game
    (frozen factors), to round-off; random policies cost more."""
    pr = make_problem(SCENARIO, SolverConfig(n=16, transport="muscl"))
    zero = np.zeros((pr.steps, 16, 16))
    population = policy_flow(pr, zero, zero)
    cp = nash_coupling(pr, population)
    u, vx, vy = pr.hjb.solve(cp.c, cp.f, population=population.population(pr.acting))
    value = float(np.sum(pr.m0 * u[0]) * pr.grid.h**2)
    forward = flow_cost(pr, cp, policy_flow(pr, vx, vy, against=population))
    assert abs(forward - value) < 1e-12 * abs(value)
    rng = np.random.default_rng(0)
    for scale in (0.5, 2.0):
        wx = np.clip(vx + rng.normal(0, scale, vx.shape), -10, 10)
        wy = np.clip(vy + rng.normal(0, scale, vy.shape), -10, 10)
        assert flow_cost(pr, cp, policy_flow(pr, wx, wy, against=population)) > value


@pytest.mark.parametrize("method", ["adaptive", "damped"])
def test_muscl_nash_iterates_are_exact_and_converge(method):
    """Every iterate is a policy's own flow (damped: the mean velocity's), so every logged
    exploitability is an exact gap >= 0; mass and positivity hold; the returned policy's
    exploitability is below the tolerance."""
    from mfg.nash import solve_nash

    sol = solve_nash(make_problem(SCENARIO, SolverConfig(n=16, transport="muscl", method=method,
                                                         rtol=1e-4, max_iter=60)))
    e = np.array([r["exploitability"] for r in sol.history])
    assert sol.converged
    assert np.all(e >= -1e-12 * abs(sol.history[0]["exploitability"]))
    assert max(r["mass_error"] for r in sol.history) < 1e-12
    assert min(r["min_density"] for r in sol.history) >= 0.0
    assert -1e-12 <= sol.exploitability <= 1e-3 * e[0]


def test_muscl_refused_by_the_full_cooperative_nlp():
    with pytest.raises(UserInputError, match="cooperative = 'nlp' needs a donor-cell transport"):
        SolverConfig(n=6, transport="muscl", cooperative="nlp")
