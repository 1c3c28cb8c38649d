"""The per-cell Hamiltonian of the HJB, built in CasADi, and its evaluation on a whole grid.

With the running cost l(x, v, t) = (c/2)|v|^2 + f and |v| <= v_max, the Hamiltonian of one cell
at the one-sided differences p = (Dx^+ w, Dx^- w, Dy^+ w, Dy^- w) of a value w is

    H(p) = min_{|v| <= v_max} [ c |v|^2 / 2 + f + vx^+ p_0 - vx^- p_1 + vy^+ p_2 - vy^- p_3 ].

CasADi is the engine: the Hamiltonian (the min in closed form with the speed-bound projection),
its minimiser and its Jacobian dH/dp (which is the FPK transport coefficients
(vx^+, -vx^-, vy^+, -vy^-)) are one symbolic SX function, built once per process
(``hamiltonian_function.cache_info()``); CasADi generates its C code, which is compiled once
per process into a loop over the cells (:mod:`mfg.hamiltonian_kernel`;
``CellHamiltonian.compiled``), or, without a C compiler, mapped over the cells in CasADi's
virtual machine. Every transport's backward step (:mod:`mfg.hjb_steps`) evaluates it through
one :class:`CellHamiltonian`.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from mfg.grid import Grid
from mfg.hamiltonian_kernel import GridKernel, compile_grid_kernel

_TINY = 1e-200  # keeps d|b|/db finite at b = 0 (CasADi evaluates both sides of a branch)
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


class CellHamiltonian:
    """CasADi's Hamiltonian on every cell of one grid, with its argument and result buffers
    (the numbers change per evaluation, the function does not). The costs (c, f) of the
    current step are set once (:meth:`set_costs`) and read by the backward steps."""

    def __init__(self, grid: Grid, v_max: float, jit: bool = True) -> None:
        self.grid = grid
        N = grid.size
        self._p = np.zeros(N * 4)
        self.c = np.zeros(N)  # the current step's costs, flat (N,)
        self.f = np.zeros(N)
        self._res = np.zeros(N * RESULTS)
        kernel = grid_kernel() if jit else None
        self.compiled = kernel is not None  # CasADi's C code (else its virtual machine)
        if kernel is not None:
            self._eval = functools.partial(kernel, self._p, self.c, self.f, float(v_max),
                                           self._res)
        else:  # CasADi's virtual machine, mapped once per grid, zero-copy buffers
            self._v = np.full(N, float(v_max))
            self._buf, self._eval = hamiltonian_function().map(N).buffer()
            for i, a in enumerate((self._p, self.c, self.f, self._v)):
                self._buf.set_arg(i, memoryview(a))
            self._buf.set_res(0, memoryview(self._res))

    def set_costs(self, c: np.ndarray, f: np.ndarray) -> None:
        self.c[:] = c.reshape(-1)
        self.f[:] = f.reshape(-1)

    def hamiltonian(self, p: np.ndarray, c: np.ndarray, f: np.ndarray):
        """Evaluate the CasADi Hamiltonian on all cells: (H, jac) with shapes (N,), (N, 4)."""
        self._p[:] = p.reshape(-1)
        self.set_costs(c, f)
        self._eval()
        r = self._res.reshape(-1, RESULTS)
        return r[:, 0].copy(), r[:, 1:5].copy()

    def evaluate_at(self, w: np.ndarray, scale: np.ndarray | None = None) -> np.ndarray:
        """CasADi's (H, dH/dp, vx, vy) at the one-sided differences of w, each times ``scale``
        (n, n, 4) when given, as (n, n, 7) in its result buffer (overwritten by the next
        evaluation)."""
        n = self.grid.n
        # differences go straight into CasADi's argument buffer (no copies)
        p = one_sided_differences(w, self.grid.h, self._p.reshape(n, n, 4))
        if scale is not None:
            p *= scale
        self._eval()
        return self._res.reshape(n, n, RESULTS)
