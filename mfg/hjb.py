"""HJB  -du/dt - (sigma^2/2) Lap u + H(x, grad u, t) = 0, u(T) = u_T, zero-flux walls, with the
running cost l(x, v, t) = (c(x,t)/2)|v|^2 + f(x,t) and |v| <= v_max (docs/model.md §4).

The backward step is the exact adjoint of the FPK step of the configured transport
(:data:`mfg.transport.TRANSPORTS`; the steps in :mod:`mfg.hjb_steps`). For the explicit
donor-cell step m^{k+1} = B^{-1} T(v^k) m^k of :mod:`mfg.fpk_steps`:

    w = B^{-1} u^{k+1},
    u^k_i = w_i + dt * min_{|v| <= v_max} [ c_i |v|^2 / 2 + f_i
              + vx^+ Dx^+ w_i - vx^- Dx^- w_i + vy^+ Dy^+ w_i - vy^- Dy^- w_i ],

with one-sided differences D^+ w_i = (w_E - w_i)/h, D^- w_i = (w_i - w_W)/h (zero through a
wall). For fixed v the bracket's transport part is exactly (T(v)^T w)_i, so the step is
u^k = dt l(v*) + T(v*)^T B^{-1} u^{k+1}: monotone (T >= 0 under the time-step bound
dt sqrt(2) v_max <= h, B^{-1} >= 0) and, by the envelope theorem, its linearisation in u^{k+1}
is (B^{-1} T(v*))^T, the transpose of the FPK step. The implicit and muscl steps are the
adjoints of theirs in the same way (:mod:`mfg.hjb_steps`).

The per-cell min is CasADi's Hamiltonian, compiled once per process (:mod:`mfg.hamiltonian`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from mfg.grid import Grid
from mfg.hamiltonian import CellHamiltonian
from mfg.hjb_steps import Population, StepResult
from mfg.runs.config import UserInputError
from mfg.transport import transport_scheme


class HJB:
    """The compiled backward solver on one grid (made by :func:`make_hjb`): the grid's
    Hamiltonian (``cells``) and the transport's backward step (``backward``)."""

    def __init__(self, grid: Grid, sigma: float, dt: float, v_max: float, jit: bool = True,
                 transport: str = "explicit"):
        scheme = transport_scheme(transport)
        if scheme.courant_bounded and dt * np.sqrt(2.0) * v_max > grid.h * (1 + 1e-12):
            raise UserInputError(
                f"time step dt = {dt:g} s breaks the monotonicity bound dt*sqrt(2)*v_max <= h:"
                f" allowed dt <= {grid.h / (np.sqrt(2.0) * v_max):.4g} s")
        self.grid, self.dt, self.v_max, self.transport = grid, dt, v_max, transport
        self.scheme = scheme
        self.nu = 0.5 * sigma * sigma
        self.cells = CellHamiltonian(grid, v_max, jit)
        self.compiled = self.cells.compiled  # CasADi's C code (else its virtual machine)
        self.backward = scheme.hjb_step(self.cells, grid, sigma, dt, v_max)

    def hamiltonian(self, p: np.ndarray, c: np.ndarray, f: np.ndarray):
        """Evaluate the CasADi Hamiltonian on all cells: (H, jac) with shapes (N,), (N, 4)."""
        return self.cells.hamiltonian(p, c, f)

    def step(self, u_next: np.ndarray, c: np.ndarray, f: np.ndarray,
             factors: np.ndarray | None = None) -> StepResult:
        """One backward step; ``factors`` (muscl): the flux factors G (4, n, n) of the
        population at this step (:func:`mfg.muscl.flux_factors`)."""
        self.cells.set_costs(c, f)
        return self.backward(u_next, factors)

    def population_factors(self, population: Population, k: int) -> np.ndarray | None:
        """What the step k of this transport takes from the population (m (K, n, n) acting
        densities, vx, vy (K, n, n)): muscl's flux factors G^k; None for the others."""
        return self.backward.factors(population, k)

    def solve(self, c: np.ndarray, f: np.ndarray, u_T: np.ndarray | None = None,
              population: Population = None):
        """Backward sweep: c, f of shape (K, n, n); returns u (K+1, n, n), vx, vy (K, n, n).
        ``population`` (muscl, required): (m, vx, vy), each (K, n, n), the densities the
        population's steps act on and its velocities, from which the flux factors come."""
        K, n = c.shape[0], self.grid.n
        if self.scheme.population_dependent and population is None:
            raise ValueError(f"{self.transport} transport: the HJB needs the population"
                             " (m, vx, vy)")
        u = np.zeros((K + 1, n, n))
        vx, vy = np.zeros((K, n, n)), np.zeros((K, n, n))
        if u_T is not None:
            u[K] = u_T
        for k in range(K - 1, -1, -1):
            r = self.step(u[k + 1], c[k], f[k], self.population_factors(population, k))
            u[k], vx[k], vy[k] = r.u, r.vx, r.vy
        return u, vx, vy

    def linearisation(self, jac: np.ndarray) -> sp.csr_matrix:
        """L = I + dt sum_dir (dH/dp_dir) D_dir from CasADi's Jacobian: the step's derivative
        in u^{k+1} is L B^{-1}; adjointness says L == T(v*)^T (checked in the tests)."""
        n, r = self.grid.n, self.dt / self.grid.h
        idx = np.arange(self.grid.size).reshape(n, n)
        rows, cols, vals = [idx.ravel()], [idx.ravel()], [np.ones(self.grid.size)]
        # (dir, neighbour slice, own slice, sign of the neighbour in the difference)
        for d, own, nb, sign in ((0, np.s_[:-1, :], np.s_[1:, :], 1.0),
                                 (1, np.s_[1:, :], np.s_[:-1, :], -1.0),
                                 (2, np.s_[:, :-1], np.s_[:, 1:], 1.0),
                                 (3, np.s_[:, 1:], np.s_[:, :-1], -1.0)):
            coef = r * jac[..., d][own].ravel()
            rows += [idx[own].ravel(), idx[own].ravel()]
            cols += [idx[nb].ravel(), idx[own].ravel()]
            vals += [sign * coef, -sign * coef]
        return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(self.grid.size, self.grid.size))


def make_hjb(grid: Grid, *, sigma: float, dt: float, v_max: float, jit: bool = True,
             transport: str = "explicit") -> HJB:
    """Compile the HJB step on ``grid`` (CasADi map + factorisation or sweeps, once)."""
    return HJB(grid, sigma, dt, v_max, jit, transport)
