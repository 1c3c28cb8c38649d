"""The backward HJB step of each transport scheme, the exact adjoint of its FPK step
(:mod:`mfg.fpk_steps`); :mod:`mfg.transport` registers each pair.

Every step takes u^{k+1} (n, n) and the costs of step k already set on the grid's
:class:`~mfg.hamiltonian.CellHamiltonian`, and returns u^k with the minimising feedback and
CasADi's dH/dp (the FPK transport coefficients of that feedback):

- :class:`DonorCellStep` (explicit donor cell): w = B^{-1} u^{k+1},
  u^k = w + dt H(D w), i.e. u^k = dt l(v*) + T(v*)^T B^{-1} u^{k+1}: monotone under the
  time-step bound dt sqrt(2) v_max <= h, and its linearisation in u^{k+1} is
  (B^{-1} T(v*))^T, the transpose of the FPK step (envelope theorem).
- :class:`ImplicitStep` (implicit donor cell): u^k - dt nu Lap u^k - dt H(D u^k) = u^{k+1},
  a cell-by-cell concave equation solved by Newton's method, which here is Howard's policy
  iteration: dH/dp at the iterate is the policy's transport coefficients, its Newton matrix is
  M(v)^T, and each iterate solves M(v_j)^T u = u^{k+1} + dt l(v_j) exactly, so the returned u^k
  is the exact value of the returned policy and the linearisation is M(v*)^{-T}, the transpose
  of the implicit FPK step. No time-step bound.
- :class:`MusclStep`: the explicit step with every one-sided difference scaled by the
  population's flux factor G (:mod:`mfg.muscl`) and w = E u^{k+1}:
  u^k = dt l(v*) + T(v*; G)^T E u^{k+1}, the exact Bellman equation of the chain one UAV follows
  in that population (G from the population's flow, :meth:`MusclStep.factors`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mfg import muscl
from mfg.diffusion import diffusion_factor
from mfg.fpk_steps import muscl_factor_bound
from mfg.grid import Grid
from mfg.hamiltonian import CellHamiltonian
from mfg.implicit import StepOperator

NEWTON_TOL = 1e-11  # implicit step: stop when the HJB residual <= this x the value's scale
MAX_NEWTON = 50

# the population's flow as the HJB sees it: (m, vx, vy), each (K, n, n); None for the
# transports whose step does not depend on the population
Population = tuple[np.ndarray, np.ndarray, np.ndarray] | None


@dataclass
class StepResult:
    u: np.ndarray  # (n, n) value at step k
    vx: np.ndarray  # (n, n) optimal feedback for step k
    vy: np.ndarray
    jac: np.ndarray  # (n, n, 4) dH/dp: the FPK transport coefficients
    newton_iterations: int = 0  # implicit step: policy solves it took (0: explicit step)


class NewtonError(RuntimeError):
    """The implicit HJB step's Newton iteration did not reach its tolerance."""


class DonorCellStep:
    """The explicit donor-cell step: w = B^{-1} u^{k+1}, u^k = w + dt H(D w)."""

    def __init__(self, cells: CellHamiltonian, grid: Grid, sigma: float, dt: float,
                 v_max: float) -> None:
        self.cells, self.grid, self.dt = cells, grid, dt
        self.solve_b = diffusion_factor(grid, sigma, dt)

    def factors(self, population: Population, k: int) -> None:
        """Nothing of the population enters this step."""
        return None

    def __call__(self, u_next: np.ndarray, factors: np.ndarray | None = None) -> StepResult:
        n = self.grid.n
        w = self.solve_b(u_next.ravel()).reshape(n, n)
        r = self.cells.evaluate_at(w)
        u = w + self.dt * r[..., 0]
        return StepResult(u, r[..., 5].copy(), r[..., 6].copy(), r[..., 1:5].copy())


class ImplicitStep:
    """Newton (= policy iteration) on B u - dt H(D u) = u^{k+1}, from u = u^{k+1}."""

    def __init__(self, cells: CellHamiltonian, grid: Grid, sigma: float, dt: float,
                 v_max: float) -> None:
        self.cells, self.grid, self.dt, self.v_max = cells, grid, dt, v_max
        self.nu = 0.5 * sigma * sigma
        self.operator = StepOperator(grid.n, grid.h, dt, self.nu)
        self.newton_iterations = 0  # summed over all implicit steps (for benchmarks)

    def factors(self, population: Population, k: int) -> None:
        """Nothing of the population enters this step."""
        return None

    def __call__(self, u_next: np.ndarray, factors: np.ndarray | None = None) -> StepResult:
        g, dt, op, c, f = self.grid, self.dt, self.operator, self.cells.c, self.cells.f
        # the residual's round-off grows with the operator's entries: eps (1 + 4 d + 2 r v_max)
        scale = (max(float(np.max(np.abs(u_next))), dt * float(np.max(np.abs(f))), 1e-300)
                 * (1.0 + 4.0 * op.d + 2.0 * op.r * self.v_max))
        u, policy = np.array(u_next, dtype=float), None
        for it in range(MAX_NEWTON + 1):
            r = self.cells.evaluate_at(u)
            # B u - dt H(D u) - u^{k+1}: the current policy's suboptimality (zero at the root)
            residual = (u - (dt * self.nu) * (g.laplacian @ u.ravel()).reshape(u.shape)
                        - dt * r[..., 0] - u_next)
            jac, vx, vy = r[..., 1:5].copy(), r[..., 5].copy(), r[..., 6].copy()
            # Converged: the residual is round-off, or the policy repeats (then u is exactly
            # the value of a policy that is its own improvement: Howard's iteration has ended).
            if policy is not None and (float(np.max(np.abs(residual))) <= NEWTON_TOL * scale
                                       or (np.array_equal(vx, policy[0])
                                           and np.array_equal(vy, policy[1]))):
                self.newton_iterations += it
                return StepResult(u, *policy, newton_iterations=it)
            if it == MAX_NEWTON:
                break
            running = 0.5 * c.reshape(vx.shape) * (vx * vx + vy * vy) + f.reshape(
                vx.shape)  # l(v) of the policy
            coef = op.coefficients(vx, vy)
            u = op.solve(coef, u_next + dt * running, x0=u, transpose=True)
            policy = (vx, vy, jac)
        raise NewtonError(f"the implicit HJB step did not converge in {MAX_NEWTON} Newton"
                          f" iterations (residual {float(np.max(np.abs(residual))):.3g},"
                          f" scale {scale:.3g})")


class MusclStep:
    """u^k = dt l(v*) + T(v*; G)^T E u^{k+1}: the Hamiltonian at the differences scaled by G
    (the share of a face's donor-cell flux the population's second-order flux moves)."""

    def __init__(self, cells: CellHamiltonian, grid: Grid, sigma: float, dt: float,
                 v_max: float) -> None:
        self.cells, self.grid, self.dt = cells, grid, dt
        self.diffusion = muscl.make_diffusion(grid.n, grid.h, dt, 0.5 * sigma * sigma)
        self.g_max = muscl_factor_bound(grid, dt, v_max)
        self.reg_speed = muscl.regularisation_speed(v_max, grid.n)

    def factors(self, population: Population, k: int) -> np.ndarray:
        """G^k (4, n, n) from the population (m (K, n, n) acting densities, vx, vy)."""
        m, vx, vy = population
        return muscl.flux_factors(m[k], vx[k], vy[k], self.dt, self.grid.h, self.g_max,
                                  self.reg_speed)

    def __call__(self, u_next: np.ndarray, factors: np.ndarray) -> StepResult:
        w = self.diffusion(u_next)
        scale = np.moveaxis(factors, 0, -1)
        r = self.cells.evaluate_at(w, scale)
        u = w + self.dt * r[..., 0]
        # dH/d(differences) = dH/d(scaled differences) x G: the step's transport coefficients / r
        return StepResult(u, r[..., 5].copy(), r[..., 6].copy(), r[..., 1:5] * scale)
