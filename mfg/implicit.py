"""The implicit donor-cell step operator  M(v) = I + dt A(v) - dt nu Lap  and its solves.

A(v) is the donor-cell transport of :mod:`mfg.fpk` (the mass of cell i leaves with the cell's own
velocity: a share dt vx^+/h through the east face, dt vx^-/h through the west face, likewise in
y; a face on a wall carries nothing), so column i of M depends on v_i only. Solving

    M(v^k) m^{k+1} = m^k        (the implicit FPK step)
    M(v^k)^T u^k = u^{k+1} + dt l(v^k)   (the implicit HJB step for a fixed policy)

is the fully implicit (backward Euler) scheme of Achdou & Capuzzo-Dolcetta: unconditionally
stable, no time-step bound. The columns of M sum to one (mass to round-off) and M is an
M-matrix (positive diagonal, non-positive off-diagonal, strictly column diagonally dominant),
so M^{-1} >= 0 (m stays >= 0).

The solves use symmetric Gauss-Seidel sweeps in the four grid orderings (numba): an upwind
system is solved almost exactly by one sweep in the flow's direction, and for an M-matrix every
Gauss-Seidel update of a non-negative right-hand side is non-negative (no cancellation). A
system the sweeps do not reduce to the tolerance (strong diffusion, circulating flows) falls
back to a sparse LU factorisation without pivoting, which keeps the same properties.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

RESIDUAL_TOL = 1e-14  # relative L1 residual: mass conservation needs the solve to round-off
MAX_SWEEPS = 120  # Gauss-Seidel sweeps before the sparse LU takes over (about its cost)
CHECK_EVERY = 4  # sweeps (one per ordering) between residual checks


def face_coefficients(vx: np.ndarray, vy: np.ndarray, r: float) -> np.ndarray:
    """(4, n, n) donor-cell shares r (vx^+, vx^-, vy^+, vy^-) leaving each cell through its
    east, west, north and south faces; zero through a wall. r = dt / h."""
    out = np.empty((4,) + vx.shape)
    np.maximum(vx, 0.0, out=out[0])
    np.maximum(-vx, 0.0, out=out[1])
    np.maximum(vy, 0.0, out=out[2])
    np.maximum(-vy, 0.0, out=out[3])
    out *= r
    out[0, -1, :] = 0.0
    out[1, 0, :] = 0.0
    out[2, :, -1] = 0.0
    out[3, :, 0] = 0.0
    return out


def diagonal(coef: np.ndarray, d: float) -> np.ndarray:
    """(n, n) diagonal of M (and of M^T): 1 + the shares leaving the cell + d x its number of
    neighbours (the diffusion's)."""
    n = coef.shape[1]
    neighbours = np.full((n, n), 4.0)
    neighbours[0, :] -= 1
    neighbours[-1, :] -= 1
    neighbours[:, 0] -= 1
    neighbours[:, -1] -= 1
    return 1.0 + coef.sum(axis=0) + d * neighbours


def stencil(coef: np.ndarray, d: float, transpose: bool) -> np.ndarray:
    """(n, n, 6) per cell: weights of the west, east, south and north neighbours (zero at a
    wall), 1 / diag and diag, so that row (i, j) of M (or M^T) reads
    diag x_ij - sum_q weight_q x_neighbour(q). One array, so a sweep reads one cache line."""
    n = coef.shape[1]
    st = np.zeros((n, n, 6))
    if transpose:  # row of M^T: what the cell's own mass sends to each neighbour
        st[1:, :, 0] = coef[1, 1:, :] + d
        st[:-1, :, 1] = coef[0, :-1, :] + d
        st[:, 1:, 2] = coef[3, :, 1:] + d
        st[:, :-1, 3] = coef[2, :, :-1] + d
    else:  # row of M: what each neighbour sends into the cell
        st[1:, :, 0] = coef[0, :-1, :] + d
        st[:-1, :, 1] = coef[1, 1:, :] + d
        st[:, 1:, 2] = coef[2, :, :-1] + d
        st[:, :-1, 3] = coef[3, :, 1:] + d
    st[..., 5] = diagonal(coef, d)
    st[..., 4] = 1.0 / st[..., 5]
    return st


@numba.njit(cache=True)
def _residual(st, b, xp):
    """Relative L1 residual of diag x - sum w x_nb = b; xp is x padded with a zero border."""
    n = b.shape[0]
    res = 0.0
    bnorm = 0.0
    for i in range(n):
        for j in range(n):
            y = (st[i, j, 5] * xp[i + 1, j + 1] - st[i, j, 0] * xp[i, j + 1]
                 - st[i, j, 1] * xp[i + 2, j + 1] - st[i, j, 2] * xp[i + 1, j]
                 - st[i, j, 3] * xp[i + 1, j + 2])
            res += abs(b[i, j] - y)
            bnorm += abs(b[i, j])
    return res / (bnorm if bnorm > 0.0 else 1.0)


@numba.njit(cache=True)
def _sweep(st, b, xp, i0, si, j0, sj):
    """One Gauss-Seidel sweep, rows from i0 in steps si, columns from j0 in steps sj."""
    n = b.shape[0]
    for a in range(n):
        i = i0 + si * a
        for c in range(n):
            j = j0 + sj * c
            xp[i + 1, j + 1] = (b[i, j] + st[i, j, 0] * xp[i, j + 1]
                                + st[i, j, 1] * xp[i + 2, j + 1]
                                + st[i, j, 2] * xp[i + 1, j]
                                + st[i, j, 3] * xp[i + 1, j + 2]) * st[i, j, 4]


@numba.njit(cache=True)
def _sweeps(st, b, xp, tol, max_sweeps, check_every):
    """Gauss-Seidel sweeps on the padded xp in place, cycling the four orderings; returns
    (sweeps, relative L1 residual) once the residual is below tol or max_sweeps is reached."""
    n = b.shape[0]
    sweeps = 0
    while True:
        res = _residual(st, b, xp)
        if res <= tol or sweeps >= max_sweeps:
            return sweeps, res
        for k in range(check_every):
            o = (sweeps + k) % 4
            if o % 2 == 0:
                i0, si = 0, 1
            else:
                i0, si = n - 1, -1
            if o < 2:
                j0, sj = 0, 1
            else:
                j0, sj = n - 1, -1
            _sweep(st, b, xp, i0, si, j0, sj)
        sweeps += check_every


@dataclass
class SolveStats:
    """What the solves of one operator cost (for benchmarks and tests); ``lu_fallbacks``
    counts the solves done by the sparse LU."""

    solves: int = 0
    sweeps: int = 0
    lu_fallbacks: int = 0


def step_matrix(coef: np.ndarray, d: float) -> sp.csc_matrix:
    """M as a sparse matrix (the LU fallback, adjointness checks and the NLP)."""
    n = coef.shape[1]
    idx = np.arange(n * n).reshape(n, n)
    diag = diagonal(coef, d)
    rows, cols, vals = [idx.ravel()], [idx.ravel()], [diag.ravel()]
    # (share index, source cells, destination cells): column = source, row = destination
    for q, src, dst in ((0, np.s_[:-1, :], np.s_[1:, :]), (1, np.s_[1:, :], np.s_[:-1, :]),
                        (2, np.s_[:, :-1], np.s_[:, 1:]), (3, np.s_[:, 1:], np.s_[:, :-1])):
        rows.append(idx[dst].ravel())
        cols.append(idx[src].ravel())
        vals.append(-(coef[q][src] + d).ravel())
    return sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(n * n, n * n))


class StepOperator:
    """Solves with M(v) and M(v)^T on one grid for a given dt and nu (numbers change per call,
    the compiled sweeps do not)."""

    def __init__(self, n: int, h: float, dt: float, nu: float) -> None:
        self.n, self.r, self.d = n, dt / h, dt * nu / (h * h)
        self._xp = np.zeros((n + 2, n + 2))  # the iterate with a zero border: no branches
        self.stats = SolveStats()
        # Once the sweeps fail (diffusion-dominated: dt nu / h^2 large, the same for every
        # later solve of this operator), go straight to the LU instead of sweeping again.
        self.direct = False

    def coefficients(self, vx: np.ndarray, vy: np.ndarray) -> np.ndarray:
        return face_coefficients(vx, vy, self.r)

    def solve(self, coef: np.ndarray, b: np.ndarray, x0: np.ndarray | None = None,
              transpose: bool = False) -> np.ndarray:
        """x with M x = b (or M^T x = b), from the guess x0 (default b)."""
        b = np.ascontiguousarray(b, dtype=float)
        self.stats.solves += 1
        res = np.inf
        if not self.direct:
            xp = self._xp
            xp[1:-1, 1:-1] = b if x0 is None else x0
            sweeps, res = _sweeps(stencil(coef, self.d, transpose), b, xp, RESIDUAL_TOL,
                                  MAX_SWEEPS, CHECK_EVERY)
            x = xp[1:-1, 1:-1].copy()
            self.stats.sweeps += sweeps
        if res > RESIDUAL_TOL:
            self.stats.lu_fallbacks += 1
            self.direct = True
            M = step_matrix(coef, self.d)
            lu = spla.splu(M, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                           options={"SymmetricMode": True})
            x = lu.solve(b.ravel(), trans="T" if transpose else "N").reshape(b.shape)
        return x
