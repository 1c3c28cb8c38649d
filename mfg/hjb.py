"""HJB  -du/dt - (sigma^2/2) Lap u + H(x, grad u, t) = 0, u(T) = u_T, zero-flux walls, with the
running cost l(x, v, t) = (c(x,t)/2)|v|^2 + f(x,t) and |v| <= v_max (docs/model.md §4).

The backward step is the exact adjoint of the FPK step of :mod:`mfg.fpk`
(m^{k+1} = B^{-1} T(v^k) m^k):

    w = B^{-1} u^{k+1},
    u^k_i = w_i + dt * min_{|v| <= v_max} [ c_i |v|^2 / 2 + f_i
              + vx^+ Dx^+ w_i - vx^- Dx^- w_i + vy^+ Dy^+ w_i - vy^- Dy^- w_i ],

with one-sided differences D^+ w_i = (w_E - w_i)/h, D^- w_i = (w_i - w_W)/h (zero through a
wall). For fixed v the bracket's transport part is exactly (T(v)^T w)_i, so the step is
u^k = dt l(v*) + T(v*)^T B^{-1} u^{k+1}: monotone (T >= 0 under the time-step bound
dt sqrt(2) v_max <= h, B^{-1} >= 0) and, by the envelope theorem, its linearisation in u^{k+1}
is (B^{-1} T(v*))^T, the transpose of the FPK step.

With ``transport="implicit"`` the step is the fully implicit one whose adjoint is the implicit
FPK step M(v^k) m^{k+1} = m^k of :mod:`mfg.implicit`:

    u^k - dt nu Lap u^k - dt H(D u^k) = u^{k+1},

a cell-by-cell concave equation solved by Newton's method, which here is Howard's policy
iteration: CasADi's dH/dp at the iterate is the policy's transport coefficients, its Newton
matrix is M(v)^T, and each iterate solves M(v_j)^T u = u^{k+1} + dt l(v_j) exactly, so the
returned u^k is the exact value of the returned policy and the linearisation is M(v*)^{-T},
the transpose of the FPK step. No time-step bound.

With ``transport="muscl"`` the step is the explicit one with every one-sided difference scaled
by the population's flux factor G (:mod:`mfg.muscl`) and w = E u^{k+1}:
u^k = dt l(v*) + T(v*; G)^T E u^{k+1}, the exact Bellman equation of the chain one UAV follows in
that population (the factors come from ``population`` in :meth:`HJB.solve`).

CasADi is the engine of the step: the per-cell Hamiltonian (the min above, in closed form with
the speed-bound projection), its minimiser and its Jacobian dH/dp (which is the FPK transport
coefficients (vx^+, -vx^-, vy^+, -vy^-)) are one symbolic SX function, built once per process
(``hamiltonian_function.cache_info()``); CasADi generates its C code, which is compiled once
per process into a loop over the cells (:mod:`mfg.hamiltonian_kernel`; ``HJB.compiled``), or,
without a C compiler, mapped over the cells in CasADi's virtual machine.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp

from mfg import muscl
from mfg.diffusion import diffusion_factor
from mfg.fpk import check_transport, muscl_factor_bound
from mfg.grid import Grid
from mfg.hamiltonian_kernel import GridKernel, compile_grid_kernel
from mfg.implicit import StepOperator
from mfg.runs.config import UserInputError

_TINY = 1e-200  # keeps d|b|/db finite at b = 0 (CasADi evaluates both sides of a branch)
NEWTON_TOL = 1e-11  # implicit step: stop when the HJB residual <= this x the value's scale
MAX_NEWTON = 50
RESULTS = 7  # per cell: H, dH/dp (4), vx, vy


@functools.cache
def hamiltonian_function() -> ca.Function:
    """Per-cell (p[4], c, f, v_max) -> [H; dH/dp; vx; vy] with p = (Dx^+ w, Dx^- w, Dy^+ w,
    Dy^- w) and (vx, vy) the minimiser.

    The minimiser decouples by axis: moving east gains a = max(-Dx^+ w, 0), west
    max(Dx^- w, 0); the best quadrant maximises |b|, and in it v = -b/c projected onto the
    disc |v| <= v_max (exact for an isotropic quadratic plus a linear term).

    dH/dp is CasADi's derivative of the running cost plus transport, l(v) + v.p, in p at the
    minimiser held fixed (envelope theorem: H = min_v of it), i.e. the minimiser's transport
    coefficients (vx^+, -vx^-, vy^+, -vy^-). Wherever H is differentiable this is the full
    chain rule (:func:`hamiltonian_chain_rule_jacobian`, equal in the tests); at a kink (a wall
    face with the speed bound active) it is the one-sided derivative of the chosen minimiser,
    the FPK's coefficient, where the chain rule through the projection would not be. Not
    differentiating through the projection also makes the generated code about 5x faster.

    Built once per process (``hamiltonian_function.cache_info()`` counts the builds)."""
    p, c, f, vmax, vx, vy = _minimiser()
    v = ca.SX.sym("v", 2)  # the minimiser, held fixed for the envelope derivative
    cost = _running_cost_and_transport(v[0], v[1], p, c, f)
    jac = ca.substitute(ca.jacobian(cost, p), v, ca.vertcat(vx, vy))
    H = _running_cost_and_transport(vx, vy, p, c, f)
    # cse: the minimiser's shares appear in H and in dH/dp; evaluate them once
    return ca.Function("hamiltonian", [p, c, f, vmax], [ca.cse(ca.vertcat(H, jac.T, vx, vy))])


def _minimiser():
    p = ca.SX.sym("p", 4)
    c, f, vmax = ca.SX.sym("c"), ca.SX.sym("f"), ca.SX.sym("vmax")
    east, west = ca.fmax(-p[0], 0), ca.fmax(p[1], 0)
    north, south = ca.fmax(-p[2], 0), ca.fmax(p[3], 0)
    bx = ca.if_else(east >= west, -east, west)
    by = ca.if_else(north >= south, -north, south)
    scale = ca.fmin(1, c * vmax / ca.sqrt(bx * bx + by * by + _TINY))
    return p, c, f, vmax, -bx / c * scale, -by / c * scale


def _running_cost_and_transport(vx, vy, p, c, f):
    transport = (ca.fmax(vx, 0) * p[0] + ca.fmin(vx, 0) * p[1] + ca.fmax(vy, 0) * p[2]
                 + ca.fmin(vy, 0) * p[3])
    return 0.5 * c * (vx * vx + vy * vy) + f + transport


def hamiltonian_chain_rule_jacobian() -> ca.Function:
    """(p, c, f, v_max) -> dH/dp by CasADi's chain rule through the minimiser (for tests)."""
    p, c, f, vmax, vx, vy = _minimiser()
    H = _running_cost_and_transport(vx, vy, p, c, f)
    return ca.Function("hamiltonian_jacobian", [p, c, f, vmax], [ca.jacobian(H, p).T])


@functools.cache
def grid_kernel() -> GridKernel | None:
    """CasADi's Hamiltonian generated as C and compiled once per process into a loop over
    the cells (:mod:`mfg.hamiltonian_kernel`); None without a C compiler."""
    return compile_grid_kernel(hamiltonian_function())


def numpy_hamiltonian(p: np.ndarray, c: np.ndarray, f: np.ndarray, vmax: float):
    """The same per-cell min written independently in numpy: (H, vx, vy); for cross-checks."""
    cands_x = np.stack([np.zeros_like(c), np.maximum(-p[:, 0], 0) / c,
                        -np.maximum(p[:, 1], 0) / c])
    cands_y = np.stack([np.zeros_like(c), np.maximum(-p[:, 2], 0) / c,
                        -np.maximum(p[:, 3], 0) / c])
    best = np.full(c.shape, np.inf)
    vx_b, vy_b = np.zeros_like(c), np.zeros_like(c)
    for vx in cands_x:  # enumerate the 9 quadrant candidates, project, keep the best value
        for vy in cands_y:
            s = np.hypot(vx, vy)
            k = np.where(s > vmax, vmax / np.maximum(s, 1e-300), 1.0)
            ux, uy = vx * k, vy * k
            val = (0.5 * c * (ux * ux + uy * uy) + f + np.maximum(ux, 0) * p[:, 0]
                   + np.minimum(ux, 0) * p[:, 1] + np.maximum(uy, 0) * p[:, 2]
                   + np.minimum(uy, 0) * p[:, 3])
            better = val < best
            best = np.where(better, val, best)
            vx_b, vy_b = np.where(better, ux, vx_b), np.where(better, uy, vy_b)
    return best, vx_b, vy_b


def one_sided_differences(w: np.ndarray, h: float, out: np.ndarray) -> np.ndarray:
    """Fill ``out`` (n, n, 4) with (Dx^+ w, Dx^- w, Dy^+ w, Dy^- w); zero across a wall."""
    out[...] = 0.0
    dx = (w[1:, :] - w[:-1, :]) / h
    dy = (w[:, 1:] - w[:, :-1]) / h
    out[:-1, :, 0] = dx
    out[1:, :, 1] = dx
    out[:, :-1, 2] = dy
    out[:, 1:, 3] = dy
    return out


@dataclass
class StepResult:
    u: np.ndarray  # (n, n) value at step k
    vx: np.ndarray  # (n, n) optimal feedback for step k
    vy: np.ndarray
    jac: np.ndarray  # (n, n, 4) dH/dp: the FPK transport coefficients
    newton_iterations: int = 0  # implicit step: policy solves it took (0: explicit step)


class NewtonError(RuntimeError):
    """The implicit HJB step's Newton iteration did not reach its tolerance."""


class HJB:
    """The compiled backward solver on one grid (made by :func:`make_hjb`)."""

    def __init__(self, grid: Grid, sigma: float, dt: float, v_max: float, jit: bool = True,
                 transport: str = "explicit"):
        check_transport(transport)
        if transport != "implicit" and dt * np.sqrt(2.0) * v_max > grid.h * (1 + 1e-12):
            raise UserInputError(
                f"time step dt = {dt:g} s breaks the monotonicity bound dt*sqrt(2)*v_max <= h:"
                f" allowed dt <= {grid.h / (np.sqrt(2.0) * v_max):.4g} s")
        self.grid, self.dt, self.v_max, self.transport = grid, dt, v_max, transport
        self.nu = 0.5 * sigma * sigma
        if transport == "implicit":
            self.operator = StepOperator(grid.n, grid.h, dt, self.nu)
            self.newton_iterations = 0  # summed over all implicit steps (for benchmarks)
        elif transport == "muscl":
            self.diffusion = muscl.make_diffusion(grid.n, grid.h, dt, self.nu)
            self.g_max = muscl_factor_bound(grid, dt, v_max)
            self.reg_speed = muscl.regularisation_speed(v_max, grid.n)
        else:
            self.solve_b = diffusion_factor(grid, sigma, dt)
        N = grid.size
        # argument/result buffers: the numbers change, the function does not
        self._p = np.zeros(N * 4)
        self._c = np.zeros(N)
        self._f = np.zeros(N)
        self._res = np.zeros(N * RESULTS)
        kernel = grid_kernel() if jit else None
        self.compiled = kernel is not None  # CasADi's C code (else its virtual machine)
        if kernel is not None:
            self._eval = functools.partial(kernel, self._p, self._c, self._f, float(v_max),
                                           self._res)
        else:  # CasADi's virtual machine, mapped once per grid, zero-copy buffers
            self._v = np.full(N, float(v_max))
            self._buf, self._eval = hamiltonian_function().map(N).buffer()
            for i, a in enumerate((self._p, self._c, self._f, self._v)):
                self._buf.set_arg(i, memoryview(a))
            self._buf.set_res(0, memoryview(self._res))

    def hamiltonian(self, p: np.ndarray, c: np.ndarray, f: np.ndarray):
        """Evaluate the CasADi Hamiltonian on all cells: (H, jac) with shapes (N,), (N, 4)."""
        self._p[:] = p.reshape(-1)
        self._c[:] = c.reshape(-1)
        self._f[:] = f.reshape(-1)
        self._eval()
        r = self._res.reshape(-1, RESULTS)
        return r[:, 0].copy(), r[:, 1:5].copy()

    def _evaluate_at(self, w: np.ndarray) -> np.ndarray:
        """CasADi's (H, dH/dp, vx, vy) at the one-sided differences of w, (n, n, 7), in its
        result buffer (overwritten by the next evaluation)."""
        n = self.grid.n
        # differences go straight into CasADi's argument buffer (no copies)
        one_sided_differences(w, self.grid.h, self._p.reshape(n, n, 4))
        self._eval()
        return self._res.reshape(n, n, RESULTS)

    def step(self, u_next: np.ndarray, c: np.ndarray, f: np.ndarray,
             factors: np.ndarray | None = None) -> StepResult:
        """One backward step; ``factors`` (muscl): the flux factors G (4, n, n) of the
        population at this step (:func:`mfg.muscl.flux_factors`)."""
        self._c[:] = c.reshape(-1)
        self._f[:] = f.reshape(-1)
        if self.transport == "implicit":
            return self._implicit_step(u_next)
        if self.transport == "muscl":
            return self._muscl_step(u_next, factors)
        n = self.grid.n
        w = self.solve_b(u_next.ravel()).reshape(n, n)
        r = self._evaluate_at(w)
        u = w + self.dt * r[..., 0]
        return StepResult(u, r[..., 5].copy(), r[..., 6].copy(), r[..., 1:5].copy())

    def _muscl_step(self, u_next: np.ndarray, factors: np.ndarray) -> StepResult:
        """u^k = dt l(v*) + T(v*; G)^T E u^{k+1}: the Hamiltonian at the differences scaled by
        G (the share of a face's donor-cell flux the population's second-order flux moves)."""
        n = self.grid.n
        w = self.diffusion(u_next)
        p = self._p.reshape(n, n, 4)
        one_sided_differences(w, self.grid.h, p)
        scale = np.moveaxis(factors, 0, -1)
        p *= scale
        self._eval()
        r = self._res.reshape(n, n, RESULTS)
        u = w + self.dt * r[..., 0]
        # dH/d(differences) = dH/d(scaled differences) x G: the step's transport coefficients / r
        return StepResult(u, r[..., 5].copy(), r[..., 6].copy(), r[..., 1:5] * scale)

    def population_factors(self, population, k: int) -> np.ndarray:
        """G^k from the population (m (K, n, n) acting densities, vx, vy (K, n, n))."""
        m, vx, vy = population
        return muscl.flux_factors(m[k], vx[k], vy[k], self.dt, self.grid.h, self.g_max,
                                  self.reg_speed)

    def _implicit_step(self, u_next: np.ndarray) -> StepResult:
        """Newton (= policy iteration) on B u - dt H(D u) = u^{k+1}, from u = u^{k+1}."""
        g, dt, op = self.grid, self.dt, self.operator
        # the residual's round-off grows with the operator's entries: eps (1 + 4 d + 2 r v_max)
        scale = (max(float(np.max(np.abs(u_next))), dt * float(np.max(np.abs(self._f))), 1e-300)
                 * (1.0 + 4.0 * op.d + 2.0 * op.r * self.v_max))
        u, policy = np.array(u_next, dtype=float), None
        for it in range(MAX_NEWTON + 1):
            r = self._evaluate_at(u)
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
            running = 0.5 * self._c.reshape(vx.shape) * (vx * vx + vy * vy) + self._f.reshape(
                vx.shape)  # l(v) of the policy
            coef = op.coefficients(vx, vy)
            u = op.solve(coef, u_next + dt * running, x0=u, transpose=True)
            policy = (vx, vy, jac)
        raise NewtonError(f"the implicit HJB step did not converge in {MAX_NEWTON} Newton"
                          f" iterations (residual {float(np.max(np.abs(residual))):.3g},"
                          f" scale {scale:.3g})")

    def solve(self, c: np.ndarray, f: np.ndarray, u_T: np.ndarray | None = None,
              population: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None):
        """Backward sweep: c, f of shape (K, n, n); returns u (K+1, n, n), vx, vy (K, n, n).
        ``population`` (muscl, required): (m, vx, vy), each (K, n, n), the densities the
        population's steps act on and its velocities, from which the flux factors come."""
        K, n = c.shape[0], self.grid.n
        if self.transport == "muscl" and population is None:
            raise ValueError("muscl transport: the HJB needs the population (m, vx, vy)")
        u = np.zeros((K + 1, n, n))
        vx, vy = np.zeros((K, n, n)), np.zeros((K, n, n))
        if u_T is not None:
            u[K] = u_T
        for k in range(K - 1, -1, -1):
            g = self.population_factors(population, k) if self.transport == "muscl" else None
            r = self.step(u[k + 1], c[k], f[k], g)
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
