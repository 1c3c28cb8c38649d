"""The FPK step of each transport scheme (:mod:`mfg.transport` registers each with its
adjoint HJB step): ``explicit_fpk``, ``implicit_fpk`` and ``muscl_fpk`` each compile the FPK
on a grid, ``(grid, sigma, dt, v_max) -> solve(m0, vx, vy, check=True) -> m (T+1, n, n)``.

- ``muscl``: the second-order scheme of :mod:`mfg.muscl` (limited Lax-Wendroff fluxes with
  corner transport, explicit under the Courant bound, factors frozen from the population).
- ``implicit``: m^{k+1} = M(v^k)^{-1} m^k with M = I + dt A(v) - dt nu Lap (backward Euler in
  transport too, :mod:`mfg.implicit`): no time-step bound, so the steps per slot do not grow
  with the grid; mass to round-off and m >= 0 for any dt.
- ``explicit`` (below): explicit transport, implicit diffusion, under a Courant bound.

The explicit step (docs/model.md §4, "discretisation that is known to work"):

    m^{k+1} = B^{-1} T(v^k) m^k,    B = I - dt nu Lap (implicit diffusion, nu = sigma^2 / 2),

where T(v) = I - dt A(v) is the explicit donor-cell transport: the mass of cell i moves with the
cell's own velocity, a fraction dt vx^+/h of it through the east face, dt vx^-/h through the
west face, and likewise in y; a face on the wall carries nothing. Column i of A depends on v_i
only, which is what makes the HJB of :mod:`mfg.hjb_steps` decouple cell by cell and its
linearisation equal to T(v)^T B^{-1}, the transpose of this step.

Invariants, for every input that respects the time-step bound
``dt * max(|vx| + |vy|) <= h`` (checked; refused otherwise): the columns of T and of B sum to one,
so the mass is conserved to round-off; T >= 0 entrywise and B is an M-matrix factorised without
pivoting, so m stays >= 0.
"""

from __future__ import annotations

import numba
import numpy as np
import scipy.sparse as sp

from mfg import muscl
from mfg.diffusion import diffusion_factor
from mfg.grid import Grid
from mfg.implicit import StepOperator, face_coefficients, step_matrix
from mfg.runs.config import UserInputError


def courant_number(vx: np.ndarray, vy: np.ndarray, dt: float, h: float) -> float:
    """dt max(|vx| + |vy|) / h: the share of a cell's mass that leaves in one step (<= 1)."""
    return dt * field_bounds(vx, vy)[0] / h


def field_bounds(vx: np.ndarray, vy: np.ndarray) -> tuple[float, float]:
    """(max |vx| + |vy|, max |v|) over a (T, n, n) field, in one compiled pass (no temporaries:
    these fields are large, and the muscl solve is short enough for numpy's passes to show);
    UserInputError if the field holds NaN or infinite values."""
    vx, vy = np.asarray(vx, dtype=float), np.asarray(vy, dtype=float)
    if vx.size == 0:
        return 0.0, 0.0
    abs_sum, speed2 = _field_bounds(vx.reshape((-1,) + vx.shape[-2:]),
                                    vy.reshape((-1,) + vy.shape[-2:]))
    if not np.isfinite(abs_sum):
        raise UserInputError("velocity field holds NaN or infinite values")
    return float(abs_sum), float(np.sqrt(speed2))


@numba.njit(cache=True)
def _field_bounds(vx, vy):
    abs_sum, speed2 = 0.0, 0.0
    for k in range(vx.shape[0]):
        for i in range(vx.shape[1]):
            for j in range(vx.shape[2]):
                a, b = vx[k, i, j], vy[k, i, j]
                if not (np.isfinite(a) and np.isfinite(b)):
                    return np.inf, np.inf
                abs_sum = max(abs_sum, abs(a) + abs(b))
                speed2 = max(speed2, a * a + b * b)
    return abs_sum, speed2


def check_time_step(vx: np.ndarray, vy: np.ndarray, dt: float, h: float) -> tuple[float, float]:
    """Refuse a field with NaN/inf or above the Courant bound; return (Courant number, max |v|)."""
    abs_sum, speed = field_bounds(vx, vy)
    c = dt * abs_sum / h
    if c > 1.0 + 1e-12:
        raise UserInputError(
            f"time step dt = {dt:g} s is too large for the velocity field: the bound"
            f" dt * max(|vx| + |vy|) <= h needs dt <= {h / abs_sum:.4g} s (Courant number {c:.3g})"
        )
    return c, speed


def explicit_transport(m: np.ndarray, vx: np.ndarray, vy: np.ndarray, r: float) -> np.ndarray:
    """T(v) m for (n, n) arrays, r = dt / h: donor-cell fluxes, nothing through the walls."""
    flux = face_coefficients(vx, vy, r) * m  # (4, n, n) mass leaving through E, W, N, S
    out = m - flux.sum(axis=0)
    out[1:, :] += flux[0, :-1, :]
    out[:-1, :] += flux[1, 1:, :]
    out[:, 1:] += flux[2, :, :-1]
    out[:, :-1] += flux[3, :, 1:]
    return out


def transport_matrix(grid: Grid, vx: np.ndarray, vy: np.ndarray, dt: float) -> sp.csr_matrix:
    """T(v) = I - dt A(v) as a sparse matrix (for adjointness checks): 2 I - M(v) of
    :mod:`mfg.implicit` without diffusion, since M = I + dt A - dt nu Lap."""
    M = step_matrix(face_coefficients(vx, vy, dt / grid.h), 0.0)
    return (2.0 * sp.identity(grid.size, format="csc") - M).tocsr()


def check_finite(vx: np.ndarray, vy: np.ndarray) -> None:
    if not (np.all(np.isfinite(vx)) and np.all(np.isfinite(vy))):
        raise UserInputError("velocity field holds NaN or infinite values")


def explicit_fpk(grid: Grid, sigma: float, dt: float, v_max: float | None = None):
    """The explicit donor-cell FPK: m^{k+1} = B^{-1} T(v^k) m^k, refusing a field above the
    Courant bound (``v_max`` is not needed: the bound is checked on the field itself)."""
    solve_b = diffusion_factor(grid, sigma, dt)
    n, r = grid.n, dt / grid.h

    def solve(m0: np.ndarray, vx: np.ndarray, vy: np.ndarray, check: bool = True) -> np.ndarray:
        """m of shape (T+1, n, n) from m0 (n, n) and velocities (T, n, n)."""
        if check:
            check_time_step(vx, vy, dt, grid.h)
        out = np.empty((vx.shape[0] + 1, n, n))
        out[0] = m0
        for k in range(vx.shape[0]):
            moved = explicit_transport(out[k], vx[k], vy[k], r)
            out[k + 1] = solve_b(moved.ravel()).reshape(n, n)
        return out

    return solve


def implicit_fpk(grid: Grid, sigma: float, dt: float, v_max: float | None = None):
    """The implicit donor-cell FPK: M(v^k) m^{k+1} = m^k, any dt (``v_max`` is not needed)."""
    op = StepOperator(grid.n, grid.h, dt, 0.5 * sigma * sigma)

    def solve(m0: np.ndarray, vx: np.ndarray, vy: np.ndarray, check: bool = True) -> np.ndarray:
        """m of shape (T+1, n, n): M(v^k) m^{k+1} = m^k, any dt."""
        if check:
            check_finite(vx, vy)
        out = np.empty((vx.shape[0] + 1, grid.n, grid.n))
        out[0] = m0
        for k in range(vx.shape[0]):
            out[k + 1] = op.solve(op.coefficients(vx[k], vy[k]), out[k])
        return out

    solve.operator = op  # its solve statistics, for benchmarks and tests
    return solve


def muscl_factor_bound(grid: Grid, dt: float, v_max: float) -> float:
    """g_max for controls with |v| <= v_max: then r (|vx| + |vy|) <= dt sqrt(2) v_max / h."""
    return muscl.factor_bound(dt * np.sqrt(2.0) * v_max / grid.h)


def _plain(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float)


def muscl_fpk(grid: Grid, sigma: float, dt: float, v_max: float | None = None):
    """The muscl FPK (:mod:`mfg.muscl`). ``v_max``: the speed bound of every admissible
    control, which fixes the flux factors' bound; without it the bound is taken from the
    field's own Courant number."""
    n, h, nu = grid.n, grid.h, 0.5 * sigma * sigma
    bound = None if v_max is None else muscl_factor_bound(grid, dt, v_max)
    fixed = None if bound is None else muscl.Stepper(n, h, dt, nu, bound,
                                                     muscl.regularisation_speed(v_max, n))

    def solve(m0: np.ndarray, vx: np.ndarray, vy: np.ndarray, check: bool = True,
              population: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
              ) -> np.ndarray:
        """m (T+1, n, n). Without ``population`` the flux factors of step k come from m^k and
        v^k (the population's own, nonlinear, second-order step); with ``population`` =
        (m_pop (T, n, n), vx_pop, vy_pop) they come from it, and the step is the linear
        Markov chain of one UAV deviating from that population."""
        if check:
            courant, speed = check_time_step(vx, vy, dt, h)
        elif fixed is None:
            abs_sum, speed = field_bounds(vx, vy)
            courant = dt * abs_sum / h
        step = fixed if fixed is not None else muscl.Stepper(  # no speed bound: the field's
            n, h, dt, nu, muscl.factor_bound(courant), muscl.regularisation_speed(speed, n))
        out = np.empty((vx.shape[0] + 1, n, n))
        out[0] = m0
        for k in range(vx.shape[0]):
            src = None if population is None else tuple(_plain(a[k]) for a in population)
            step(out[k], _plain(vx[k]), _plain(vy[k]), out[k + 1], src)
        return out

    return solve
