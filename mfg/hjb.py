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

CasADi is the engine of the step: the per-cell Hamiltonian (the min above, in closed form with
the speed-bound projection), its minimiser and its Jacobian dH/dp (which is the FPK transport
coefficients (vx^+, -vx^-, vy^+, -vy^-)) are one symbolic SX function, built once per process
(``BUILD_COUNT`` counts the builds), mapped over the cells once per grid and evaluated through a
zero-copy buffer at every step of every outer iteration.
"""

from __future__ import annotations

import atexit
import functools
import os
import shutil
import tempfile
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp

from mfg.fpk import check_transport, diffusion_factor
from mfg.grid import Grid
from mfg.implicit import StepOperator
from mfg.runs.config import UserInputError

BUILD_COUNT = 0  # symbolic builds of the Hamiltonian (tests check it stays at one)
JIT_USED: bool | None = None  # whether the last build was compiled to C (None: not built yet)
_TINY = 1e-200  # keeps d|b|/db finite at b = 0 (CasADi evaluates both sides of a branch)
NEWTON_TOL = 1e-11  # implicit step: stop when the HJB residual <= this x the value's scale
MAX_NEWTON = 50
RESULTS = 7  # per cell: H, dH/dp (4), vx, vy


@functools.cache
def _jit_dir() -> str:
    """A private temporary folder for CasADi's JIT files, removed when the process exits."""
    d = tempfile.mkdtemp(prefix="mfaoi-casadi-jit-")
    atexit.register(shutil.rmtree, d, ignore_errors=True)
    return d + os.sep


@functools.cache
def hamiltonian_function(jit: bool = True) -> ca.Function:
    """Per-cell (p[4], c, f, v_max) -> [H; dH/dp; vx; vy] with p = (Dx^+ w, Dx^- w, Dy^+ w,
    Dy^- w) and (vx, vy) the minimiser. (dH/dp equals the minimiser's transport coefficients
    wherever H is differentiable; at a kink, e.g. a wall face with the speed bound active, the
    chain rule through the projection differs, so the policy is taken from the minimiser.)

    The minimiser decouples by axis: moving east gains a = max(-Dx^+ w, 0), west
    max(Dx^- w, 0); the best quadrant maximises |b|, and in it v = -b/c projected onto the
    disc |v| <= v_max (exact for an isotropic quadratic plus a linear term)."""
    global BUILD_COUNT
    BUILD_COUNT += 1
    p = ca.SX.sym("p", 4)
    c, f, vmax = ca.SX.sym("c"), ca.SX.sym("f"), ca.SX.sym("vmax")
    east, west = ca.fmax(-p[0], 0), ca.fmax(p[1], 0)
    north, south = ca.fmax(-p[2], 0), ca.fmax(p[3], 0)
    bx = ca.if_else(east >= west, -east, west)
    by = ca.if_else(north >= south, -north, south)
    scale = ca.fmin(1, c * vmax / ca.sqrt(bx * bx + by * by + _TINY))
    vx, vy = -bx / c * scale, -by / c * scale
    transport = (ca.fmax(vx, 0) * p[0] + ca.fmin(vx, 0) * p[1] + ca.fmax(vy, 0) * p[2]
                 + ca.fmin(vy, 0) * p[3])
    H = 0.5 * c * (vx * vx + vy * vy) + f + transport
    out = ca.vertcat(H, ca.jacobian(H, p).T, vx, vy)
    # The compiler's files (jit_tmp*.c, .o, .so) go to a temporary folder, never the cwd.
    # (cleanup off: the whole folder is removed at exit, after CasADi is done with it.)
    opts = {"jit": True, "compiler": "shell", "jit_cleanup": False,
            "jit_options": {"flags": ["-O2"], "directory": _jit_dir(), "cleanup": False},
            } if jit else {}
    global JIT_USED
    if jit:
        try:
            fn = ca.Function("hamiltonian", [p, c, f, vmax], [out], opts)
            JIT_USED = True
            return fn
        except RuntimeError:  # no C compiler: the CasADi virtual machine computes the same
            pass
    JIT_USED = False
    return ca.Function("hamiltonian", [p, c, f, vmax], [out])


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
        if transport == "explicit" and dt * np.sqrt(2.0) * v_max > grid.h * (1 + 1e-12):
            raise UserInputError(
                f"time step dt = {dt:g} s breaks the monotonicity bound dt*sqrt(2)*v_max <= h:"
                f" allowed dt <= {grid.h / (np.sqrt(2.0) * v_max):.4g} s")
        self.grid, self.dt, self.v_max, self.transport = grid, dt, v_max, transport
        self.nu = 0.5 * sigma * sigma
        if transport == "implicit":
            self.operator = StepOperator(grid.n, grid.h, dt, self.nu)
            self.newton_iterations = 0  # summed over all implicit steps (for benchmarks)
        else:
            self.solve_b = diffusion_factor(grid, sigma, dt)
        N = grid.size
        mapped = hamiltonian_function(jit).map(N)  # once per grid, never inside the loop
        self._buf, self._eval = mapped.buffer()
        # zero-copy argument/result buffers: the numbers change, the function does not
        self._p = np.zeros(N * 4)
        self._c = np.zeros(N)
        self._f = np.zeros(N)
        self._v = np.full(N, float(v_max))
        self._res = np.zeros(N * RESULTS)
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

    def step(self, u_next: np.ndarray, c: np.ndarray, f: np.ndarray) -> StepResult:
        self._c[:] = c.reshape(-1)
        self._f[:] = f.reshape(-1)
        if self.transport == "implicit":
            return self._implicit_step(u_next)
        n = self.grid.n
        w = self.solve_b(u_next.ravel()).reshape(n, n)
        r = self._evaluate_at(w)
        u = w + self.dt * r[..., 0]
        return StepResult(u, r[..., 5].copy(), r[..., 6].copy(), r[..., 1:5].copy())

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

    def solve(self, c: np.ndarray, f: np.ndarray, u_T: np.ndarray | None = None):
        """Backward sweep: c, f of shape (K, n, n); returns u (K+1, n, n), vx, vy (K, n, n)."""
        K, n = c.shape[0], self.grid.n
        u = np.zeros((K + 1, n, n))
        vx, vy = np.zeros((K, n, n)), np.zeros((K, n, n))
        if u_T is not None:
            u[K] = u_T
        for k in range(K - 1, -1, -1):
            r = self.step(u[k + 1], c[k], f[k])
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
