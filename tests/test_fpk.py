"""FPK: convergence order against two exact solutions, invariants, and refused bad input."""

import numpy as np
import pytest
import scipy.sparse as sp

from mfg.fpk import solve_fpk
from mfg.fpk_steps import transport_matrix
from mfg.grid import Grid
from mfg.runs.config import UserInputError

SIGMA, T_END, X0, S0 = 0.1, 0.5, np.array([0.3, 0.35]), 0.08


def gaussian(mean, var):
    return lambda x, y: np.exp(-((x - mean[0]) ** 2 + (y - mean[1]) ** 2) / (2 * var)) / (
        2 * np.pi * var)


def initial(g: Grid) -> np.ndarray:
    m0 = g.cell_average(gaussian(X0, S0**2))
    return m0 / (m0.sum() * g.h**2)


def run(n: int, field, exact, transport: str = "explicit") -> float:
    """L1 error at T_END with Courant number 0.5 (dt proportional to h)."""
    g = Grid(n, 1.0)
    vx1, vy1 = field(*g.centres)
    steps = int(np.ceil(T_END / (0.5 * g.h / np.max(np.abs(vx1) + np.abs(vy1)))))
    dt = T_END / steps
    vx = np.broadcast_to(vx1, (steps, n, n))
    vy = np.broadcast_to(vy1, (steps, n, n))
    m = solve_fpk(initial(g), vx, vy, length=1.0, sigma=SIGMA, dt=dt, transport=transport)
    return float(np.abs(m[-1] - g.cell_average(exact)).sum() * g.h**2)


def observed_order(field, exact, transport, grids=(32, 64, 128)) -> float:
    errs = [run(n, field, exact, transport) for n in grids]
    return float(np.polyfit(np.log(1.0 / np.array(grids)), np.log(errs), 1)[0])


TRANSPORTS = pytest.mark.parametrize("transport", ["explicit", "implicit"])


@TRANSPORTS
def test_translating_gaussian_first_order(transport):
    v = np.array([0.3, 0.2])
    exact = gaussian(X0 + v * T_END, S0**2 + SIGMA**2 * T_END)
    order = observed_order(lambda x, y: (np.full_like(x, v[0]), np.full_like(x, v[1])), exact,
                           transport)
    assert abs(order - 1.0) < 0.2  # donor-cell + backward Euler: first order in h and dt


@TRANSPORTS
def test_ornstein_uhlenbeck_gaussian_first_order(transport):
    """Drift -theta (x - mu) has div v != 0: this checks the conservative form div(m v)."""
    theta, mu = 1.0, np.array([0.5, 0.5])
    e = np.exp(-theta * T_END)
    exact = gaussian(mu + (X0 - mu) * e, S0**2 * e**2 + SIGMA**2 * (1 - e**2) / (2 * theta))
    order = observed_order(lambda x, y: (-theta * (x - mu[0]), -theta * (y - mu[1])), exact,
                           transport)
    assert abs(order - 1.0) < 0.2


def test_mass_and_positivity_for_rough_fields_at_the_time_step_bound():
    rng = np.random.default_rng(3)
    g = Grid(24, 50.0)
    vx = rng.normal(0, 4, size=(30, 24, 24))
    vy = rng.normal(0, 4, size=(30, 24, 24))
    dt = g.h / np.max(np.abs(vx) + np.abs(vy))  # Courant number exactly 1
    m0 = rng.random((24, 24)) * (rng.random((24, 24)) < 0.3)
    m0 /= m0.sum() * g.h**2
    m = solve_fpk(m0, vx, vy, length=50.0, sigma=0.7, dt=dt)
    masses = m.sum(axis=(1, 2)) * g.h**2
    assert np.max(np.abs(masses - 1.0)) < 1e-12
    assert m.min() >= 0.0


def test_implicit_transport_keeps_mass_and_positivity_far_above_the_explicit_bound():
    rng = np.random.default_rng(4)
    g = Grid(24, 50.0)
    vx = rng.normal(0, 4, size=(30, 24, 24))
    vy = rng.normal(0, 4, size=(30, 24, 24))
    dt = 20 * g.h / np.max(np.abs(vx) + np.abs(vy))  # Courant number 20
    m0 = rng.random((24, 24)) * (rng.random((24, 24)) < 0.3)
    m0 /= m0.sum() * g.h**2
    m = solve_fpk(m0, vx, vy, length=50.0, sigma=0.7, dt=dt, transport="implicit")
    masses = m.sum(axis=(1, 2)) * g.h**2
    assert np.max(np.abs(masses - 1.0)) < 1e-12
    assert m.min() >= 0.0


def test_implicit_sweeps_agree_with_a_sparse_lu_solve():
    """Two independent solves of M(v) x = b and M(v)^T x = b: Gauss-Seidel sweeps and LU."""
    import scipy.sparse.linalg as spla

    from mfg.implicit import StepOperator, step_matrix

    rng = np.random.default_rng(5)
    n = 20
    op = StepOperator(n, 10.0, 3.0, 0.8)
    coef = op.coefficients(rng.normal(0, 2, (n, n)), rng.normal(0, 2, (n, n)))
    b = rng.random((n, n))
    M = step_matrix(coef, op.d)
    assert np.allclose(np.asarray(M.sum(axis=0)).ravel(), 1.0, atol=1e-14, rtol=0)
    assert M.diagonal().min() > 0 and (M - sp.diags(M.diagonal())).max() <= 0.0  # M-matrix
    for transpose in (False, True):
        x = op.solve(coef, b, transpose=transpose)
        ref = spla.spsolve((M.T if transpose else M).tocsc(), b.ravel()).reshape(n, n)
        assert np.max(np.abs(x - ref)) <= 1e-12 * np.max(np.abs(ref))
    assert op.stats.lu_fallbacks == 0


def test_transport_matrix_is_column_stochastic():
    rng = np.random.default_rng(0)
    g = Grid(7, 1.0)
    vx, vy = rng.normal(size=(2, 7, 7))
    T = transport_matrix(g, vx, vy, 0.9 * g.h / np.max(np.abs(vx) + np.abs(vy)))
    assert np.allclose(np.asarray(T.sum(axis=0)).ravel(), 1.0, atol=1e-14, rtol=0)
    assert T.min() >= 0.0


def test_unknown_transport_refused():
    m0 = np.full((8, 8), 1.0 / 64.0)
    v = np.zeros((2, 8, 8))
    with pytest.raises(UserInputError, match="transport = .upwind.*implicit, explicit"):
        solve_fpk(m0, v, v, length=8.0, sigma=1.0, dt=0.1, transport="upwind")


def test_time_step_above_bound_refused():
    m0 = np.full((8, 8), 1.0 / 64.0)
    v = np.full((2, 8, 8), 2.0)
    with pytest.raises(UserInputError, match=r"dt <= 0\.25"):
        solve_fpk(m0, v, v, length=8.0, sigma=1.0, dt=0.3)


@pytest.mark.parametrize("m0, msg", [(np.ones((8, 8)), "m0.sum"), (np.ones((8, 7)), "shape"),
                                     (-np.ones((8, 8)) / 64, "non-negative")])
def test_bad_density_refused(m0, msg):
    v = np.zeros((2, 8, 8))
    with pytest.raises(UserInputError, match=msg):
        solve_fpk(m0, v, v, length=8.0, sigma=1.0, dt=0.1)
