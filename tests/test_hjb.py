"""HJB step: CasADi vs numpy, adjointness with the FPK, monotonicity, build count, and the
first-order convergence against a Hopf-Cole exact solution."""

import numpy as np
import pytest

from mfg import hamiltonian, hjb
from mfg.diffusion import diffusion_factor
from mfg.fpk_steps import transport_matrix
from mfg.grid import Grid
from mfg.runs.config import UserInputError

SIGMA, C, ALPHA, T_END, VMAX = 0.3, 1.0, 0.5, 1.0, 0.5


def random_step_inputs(n=12, seed=0):
    rng = np.random.default_rng(seed)
    g = Grid(n, 100.0)
    u_next = rng.normal(0.0, 50.0, size=(n, n))
    c = rng.uniform(0.01, 0.2, size=(n, n))
    f = rng.normal(size=(n, n))
    return g, u_next, c, f


def test_casadi_hamiltonian_matches_independent_numpy_minimiser():
    rng = np.random.default_rng(1)
    N, vmax = 2500, 15.0
    p = rng.normal(0.0, 1.0, size=(N, 4))
    p[::7] = 0.0  # flat cells: v = 0
    c = rng.uniform(0.01, 1.0, size=N)
    f = rng.normal(size=N)
    solver = hjb.make_hjb(Grid(50, 50.0 * 2.0 * vmax), sigma=1.0, dt=1.0, v_max=vmax)
    H, jac = solver.hamiltonian(p, c, f)
    H_np, vx_np, vy_np = hamiltonian.numpy_hamiltonian(p, c, f, vmax)
    assert np.max(np.abs(H - H_np)) < 1e-12 * (1 + np.max(np.abs(H_np)))
    assert np.max(np.abs(jac[:, 0] + jac[:, 1] - vx_np)) < 1e-10
    assert np.max(np.abs(jac[:, 2] + jac[:, 3] - vy_np)) < 1e-10
    assert np.max(np.hypot(vx_np, vy_np)) <= vmax * (1 + 1e-12)
    assert np.max(np.hypot(vx_np, vy_np)) > 0.99 * vmax  # the bound is active somewhere


def test_generated_kernel_equals_a_hand_written_kernel_and_the_chain_rule():
    """CasADi's generated grid kernel (what the HJB step evaluates) == the hand-written numba
    kernel timed against it in benchmarks/mfg_bench.py; its envelope dH/dp == CasADi's full
    chain rule wherever H is differentiable (away from quadrant ties and the speed bound)."""
    from mfg.hamiltonian_reference import reference_grid_hamiltonian

    rng = np.random.default_rng(2)
    N, vmax = 4000, 15.0
    p = rng.normal(0.0, 1.0, size=(N, 4))
    p[::7] = 0.0
    c = rng.uniform(0.01, 1.0, size=N)
    f = rng.normal(size=N)
    solver = hjb.make_hjb(Grid(20, 20.0 * 2.0 * vmax), sigma=1.0, dt=1.0, v_max=vmax)
    kernel = hamiltonian.grid_kernel()
    assert kernel is not None and solver.compiled  # a C compiler is on the test machines
    out = np.zeros(N * 7)
    kernel(p.ravel(), c, f, vmax, out)
    ref = np.zeros((N, 7))
    reference_grid_hamiltonian(p, c, f, vmax, ref)
    assert np.max(np.abs(out.reshape(N, 7) - ref)) <= 1e-12 * (1 + np.max(np.abs(ref)))
    chain = np.asarray(hamiltonian.hamiltonian_chain_rule_jacobian().map(N)(p.T, c, f, vmax)).T
    speed = np.hypot(ref[:, 5], ref[:, 6])
    smooth = (speed < 0.99 * vmax) & (np.abs(np.abs(p[:, 0]) - np.abs(p[:, 1])) > 1e-3) & (
        np.abs(np.abs(p[:, 2]) - np.abs(p[:, 3])) > 1e-3)
    assert smooth.sum() > N / 4
    assert np.max(np.abs(chain[smooth] - ref[smooth, 1:5])) < 1e-12


def test_linearisation_is_transpose_of_fpk_step():
    g, u_next, c, f = random_step_inputs()
    vmax = 15.0
    dt = g.h / (np.sqrt(2) * vmax)
    solver = hjb.make_hjb(g, sigma=2.0, dt=dt, v_max=vmax)
    r = solver.step(u_next, c, f)
    L = solver.linearisation(r.jac)
    T = transport_matrix(g, r.vx, r.vy, dt)
    assert abs(L - T.T).max() < 1e-14
    # the step's derivative, by finite differences of the nonlinear step, is L B^{-1}
    solve_b = diffusion_factor(g, 2.0, dt)
    e = np.random.default_rng(5).normal(size=g.size)
    eps = 1e-6
    fd = (solver.step(u_next + eps * e.reshape(g.n, g.n), c, f).u
          - solver.step(u_next - eps * e.reshape(g.n, g.n), c, f).u).ravel() / (2 * eps)
    assert np.max(np.abs(fd - L @ solve_b(e))) < 1e-6 * np.max(np.abs(e))
    # discrete duality <m^{k+1}, u^{k+1}> = <m^k, (B^{-1} T)^T u^{k+1}> for the FPK step
    m = np.random.default_rng(6).random(g.size)
    lhs = solve_b(T @ m) @ u_next.ravel()
    rhs = m @ (L @ solve_b(u_next.ravel()))
    assert abs(lhs - rhs) < 1e-12 * abs(lhs)


def implicit_step_case(seed=8):
    """A step far above the explicit bound (Courant number 6) with the speed bound active."""
    g, u_next, c, f = random_step_inputs(seed=seed)
    vmax = 15.0
    dt = 6 * g.h / (np.sqrt(2) * vmax)
    return g, u_next, c, f, dt, hjb.make_hjb(g, sigma=2.0, dt=dt, v_max=vmax,
                                              transport="implicit")


def test_implicit_step_solves_the_hjb_and_its_policy_value_exactly():
    from mfg.implicit import step_matrix

    g, u_next, c, f, dt, solver = implicit_step_case()
    r = solver.step(u_next, c, f)
    assert 1 <= r.newton_iterations < 20
    assert np.max(np.hypot(r.vx, r.vy)) > 0.99 * 15.0  # the speed bound is active somewhere
    # the returned u is the exact value of the returned policy: M(v)^T u = u^{k+1} + dt l(v)
    M = step_matrix(solver.backward.operator.coefficients(r.vx, r.vy), solver.backward.operator.d)
    running = 0.5 * c * (r.vx**2 + r.vy**2) + f
    assert np.max(np.abs(M.T @ r.u.ravel() - (u_next + dt * running).ravel())) < 1e-10 * 50
    # and u solves the implicit HJB with the Hamiltonian minimised independently in numpy
    p = np.zeros((g.n, g.n, 4))
    hamiltonian.one_sided_differences(r.u, g.h, p)
    H, _, _ = hamiltonian.numpy_hamiltonian(p.reshape(-1, 4), c.ravel(), f.ravel(), 15.0)
    lap = (g.laplacian @ r.u.ravel()).reshape(g.n, g.n)
    residual = r.u - dt * solver.nu * lap - dt * H.reshape(g.n, g.n) - u_next
    assert np.max(np.abs(residual)) < 1e-9 * np.max(np.abs(u_next))


def test_implicit_linearisation_is_transpose_of_the_implicit_fpk_step():
    """d u^k / d u^{k+1} = M(v*)^{-T} (envelope theorem), M(v*)^{-1} being the FPK step."""
    import scipy.sparse.linalg as spla

    from mfg.implicit import step_matrix

    g, u_next, c, f, dt, solver = implicit_step_case(seed=9)
    r = solver.step(u_next, c, f)
    op = solver.backward.operator
    M = step_matrix(op.coefficients(r.vx, r.vy), op.d).tocsc()
    e = np.random.default_rng(10).normal(size=(g.n, g.n))
    eps = 1e-6
    fd = (solver.step(u_next + eps * e, c, f).u - solver.step(u_next - eps * e, c, f).u) / (
        2 * eps)
    assert np.max(np.abs(fd.ravel() - spla.spsolve(M.T.tocsc(), e.ravel()))) < 1e-6
    # duality: <M^{-1} m, u^{k+1} + dt l> = <m, u^k> for the FPK step of the same policy
    m = np.random.default_rng(11).random(g.size)
    running = (0.5 * c * (r.vx**2 + r.vy**2) + f).ravel()
    lhs = spla.spsolve(M, m) @ (u_next.ravel() + dt * running)
    assert abs(lhs - m @ r.u.ravel()) < 1e-10 * abs(lhs)


def test_implicit_and_explicit_steps_converge_to_each_other():
    """Two schemes, one HJB: on the Hopf-Cole case their difference shrinks like dt."""
    diffs = []
    for n in (16, 32):
        g = Grid(n, 1.0)
        K = int(np.ceil(T_END / (0.5 * g.h / (np.sqrt(2) * VMAX))))
        u = [hjb.make_hjb(g, sigma=SIGMA, dt=T_END / K, v_max=VMAX, transport=tr).solve(
            np.full((K, n, n), C), np.zeros((K, n, n)), hopf_cole(g, T_END))[0][0]
            for tr in ("explicit", "implicit")]
        diffs.append(np.max(np.abs(u[0] - u[1])))
    assert diffs[1] < 0.6 * diffs[0]


def test_step_is_monotone():
    g, u_next, c, f = random_step_inputs(seed=2)
    vmax = 15.0
    solver = hjb.make_hjb(g, sigma=1.0, dt=g.h / (np.sqrt(2) * vmax), v_max=vmax)
    bump = np.abs(np.random.default_rng(3).normal(size=u_next.shape))
    assert np.all(solver.step(u_next + bump, c, f).u >= solver.step(u_next, c, f).u - 1e-9)


def test_hamiltonian_built_once_across_grids_and_solves():
    builds = hamiltonian.hamiltonian_function.cache_info
    compiles = hamiltonian.grid_kernel.cache_info
    hamiltonian.hamiltonian_function()
    hamiltonian.grid_kernel()
    first = builds().misses, compiles().misses
    for n in (6, 9):
        s = hjb.make_hjb(Grid(n, 1.0), sigma=0.1, dt=0.01, v_max=1.0)
        for _ in range(3):
            s.solve(np.ones((4, n, n)), np.zeros((4, n, n)))
    assert (builds().misses, compiles().misses) == first == (1, 1)


def test_time_step_above_monotonicity_bound_refused():
    with pytest.raises(UserInputError, match="dt <= "):
        hjb.make_hjb(Grid(10, 100.0), sigma=1.0, dt=1.0, v_max=15.0)


def hopf_cole(g: Grid, t: float) -> np.ndarray:
    """u = -2 nu c ln phi, phi = 1 + alpha e^{-nu k^2 (T - t)} cos(pi x) cos(pi y) on [0,1]^2:
    the backward heat equation for phi (zero normal derivative on the walls) makes u solve
    -u_t - nu Lap u + |grad u|^2 / (2c) = 0 (our H with f = 0, speed bound inactive)."""
    nu = 0.5 * SIGMA**2
    X, Y = g.centres
    phi = 1 + ALPHA * np.exp(-nu * 2 * np.pi**2 * (T_END - t)) * np.cos(np.pi * X) * np.cos(
        np.pi * Y)
    return -2 * nu * C * np.log(phi)


# implicit: from n = 16 the error ratios (2.43, 2.18, 2.14) are still pre-asymptotic
@pytest.mark.parametrize("transport, grids", [("explicit", (16, 32, 64)),
                                              ("implicit", (20, 40, 80))])
def test_hopf_cole_first_order(transport, grids):
    errs, hs = [], []
    for n in grids:
        g = Grid(n, 1.0)
        K = int(np.ceil(T_END / (0.5 * g.h / (np.sqrt(2) * VMAX))))
        solver = hjb.make_hjb(g, sigma=SIGMA, dt=T_END / K, v_max=VMAX, transport=transport)
        u, vx, vy = solver.solve(np.full((K, n, n), C), np.zeros((K, n, n)), hopf_cole(g, T_END))
        assert np.max(np.hypot(vx, vy)) < 0.9 * VMAX  # the exact solution ignores the bound
        errs.append(np.max(np.abs(u[0] - hopf_cole(g, 0.0))))
        hs.append(g.h)
    order = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    print("Hopf-Cole errors", errs, "order", order)
    assert abs(order - 1.0) < 0.2, (errs, order)


def ergodic_lq_errors(n: int, sigma: float = 0.2828427124746190, q: float = 16.0,
                      horizon: float = 2.5, v_max: float = 1.5, transport: str = "explicit"):
    """HJB -> feedback -> FPK on the ergodic LQ MFG  -nu Lap u + |grad u|^2/2 + lambda =
    q|x - c|^2/2: u = (sqrt(q)/2)|x - c|^2, lambda = 2 nu sqrt(q), m = N(c, nu/sqrt(q) I).
    On a long horizon the middle of the finite-horizon solution is the ergodic one (turnpike,
    here to e^{-10}); the speed bound only acts near the walls, where m is ~ 0.
    Returns the L1 error of m, the m-weighted error of v and the error of lambda at T/2."""
    from mfg.fpk import make_fpk

    g = Grid(n, 1.0)
    K = int(np.ceil(horizon / (0.9 * g.h / (np.sqrt(2) * v_max))))
    dt, nu, sq, c = horizon / K, 0.5 * sigma**2, np.sqrt(q), 0.5
    X, Y = g.centres
    f = 0.5 * q * ((X - c) ** 2 + (Y - c) ** 2)
    solver = hjb.make_hjb(g, sigma=sigma, dt=dt, v_max=v_max, transport=transport)
    u, vx, vy = solver.solve(np.ones((K, n, n)), np.broadcast_to(f, (K, n, n)))
    m0 = g.cell_average(lambda x, y: np.exp(-((x - 0.4) ** 2 + (y - 0.55) ** 2) / 0.02))
    m = make_fpk(g, sigma, dt, transport)(m0 / (m0.sum() * g.h**2), vx, vy)
    k, var = K // 2, nu / sq
    exact = g.cell_average(lambda x, y: np.exp(-((x - c) ** 2 + (y - c) ** 2) / (2 * var))
                           / (2 * np.pi * var))
    err_m = np.abs(m[k] - exact).sum() * g.h**2
    err_v = (np.hypot(vx[k] + sq * (X - c), vy[k] + sq * (Y - c)) * exact).sum() * g.h**2
    lam = (u[k - 1] - u[k + 1]) / (2 * dt)  # -du/dt -> lambda
    err_lam = abs(np.sum(lam * exact) * g.h**2 - 2 * nu * sq)
    return np.array([err_m, err_v, err_lam])


def lq_orders(grids, transport="explicit"):
    errs = np.array([ergodic_lq_errors(n, transport=transport) for n in grids])
    return [np.polyfit(np.log(1.0 / np.array(grids)), np.log(errs[:, i]), 1)[0]
            for i in range(3)]


@pytest.mark.parametrize("transport", ["explicit", "implicit"])
def test_ergodic_lq_mfg_hjb_fpk_chain_first_order(transport):
    orders = lq_orders((16, 32, 64), transport)
    print("ergodic LQ orders (m, v, lambda)", orders)
    assert all(abs(o - 1.0) < 0.2 for o in orders), orders


@pytest.mark.slow
def test_ergodic_lq_mfg_first_order_on_finer_grids():
    orders = lq_orders((32, 64, 128))
    print("ergodic LQ orders (m, v, lambda)", orders)
    assert all(abs(o - 1.0) < 0.15 for o in orders), orders


def test_compiled_and_virtual_machine_hamiltonians_agree():
    g, u_next, c, f = random_step_inputs(seed=7)
    dt = g.h / (np.sqrt(2) * 15.0)
    a = hjb.make_hjb(g, sigma=1.0, dt=dt, v_max=15.0, jit=True).step(u_next, c, f)
    b = hjb.make_hjb(g, sigma=1.0, dt=dt, v_max=15.0, jit=False).step(u_next, c, f)
    assert np.max(np.abs(a.u - b.u)) <= 1e-12 * np.max(np.abs(a.u))
    assert np.array_equal(a.vx, b.vx) or np.max(np.abs(a.vx - b.vx)) < 1e-12


def test_implicit_step_when_diffusion_dominates_takes_the_lu_path_and_converges():
    """dt nu / h^2 ~ 1e4: the sweeps give up, the LU solves, Newton still stops (its tolerance
    scales with the operator's entries) and u is the exact value of the returned policy."""
    from mfg.fpk import make_fpk
    from mfg.implicit import step_matrix

    g, u_next, c, f = random_step_inputs(n=16, seed=12)
    dt, sigma = 50.0, 200.0
    solver = hjb.make_hjb(g, sigma=sigma, dt=dt, v_max=15.0, transport="implicit")
    assert solver.backward.operator.d > 1e3
    r = solver.step(u_next, c, f)
    assert solver.backward.operator.direct and solver.backward.operator.stats.lu_fallbacks >= 1
    M = step_matrix(solver.backward.operator.coefficients(r.vx, r.vy), solver.backward.operator.d)
    rhs = (u_next + dt * (0.5 * c * (r.vx**2 + r.vy**2) + f)).ravel()
    assert np.max(np.abs(M.T @ r.u.ravel() - rhs)) < 1e-9 * np.max(np.abs(rhs))
    m0 = np.random.default_rng(13).random((16, 16))
    m0 /= m0.sum() * g.h**2
    m = make_fpk(g, sigma, dt, "implicit")(m0, np.stack([r.vx] * 3), np.stack([r.vy] * 3))
    assert np.max(np.abs(m.sum(axis=(1, 2)) * g.h**2 - 1.0)) < 1e-12 and m.min() >= 0.0
