"""Second-order (MUSCL) transport for the FPK, with frozen limiter factors so that the step a
single UAV sees is linear in its own density and its own control.

One step, m^{k+1} = E T(v^k; G^k) m^k, is explicit:

- T(v; G) moves a share r a_q G_q of cell i's mass through face q (q = east, west, north,
  south; r = dt / h; a = (vx^+, vx^-, vy^+, vy^-), zero through a wall). With G = 1 it is the
  donor cell of :mod:`mfg.fpk`. Column i of T depends on v_i only, so the HJB of
  :mod:`mfg.hjb` stays a cell-by-cell minimum (its p is scaled by G).
- G^k is computed from the population's density and velocity (:func:`flux_factors`): for the
  population itself, r a_q G_q m_i is the flux of a limited Lax-Wendroff (one-step MUSCL)
  scheme for the flux density q = m a_q: the face value q_i + (1 - c) sigma_i / 2 from a
  monotonised-central slope sigma_i of q, the characteristic time correction (1 - c) in the
  flow's direction, and the corner-transport term -(dt/2) a_q d_perp(m v_perp), which makes
  the unsplit 2-D step second order in time. A deviating UAV sees the same G: its step is
  linear in its density and in its control, a Markov chain whose Bellman equation is the HJB.
- G is clipped to [0, g_max] with g_max * (Courant number) <= 1, so every column of T is
  non-negative and sums to one for every admissible velocity (mass to round-off, m >= 0).
- E is the diffusion: explicit, I + d Lap_h (d = dt nu / h^2, zero-flux walls), when
  d <= 1/4, where it is non-negative; otherwise backward Euler B^{-1} = (I - d h^2 Lap_h)^{-1}
  (an M-matrix's inverse, :func:`mfg.diffusion.diffusion_factor`). Both are symmetric (E^T = E) and
  first order in time, with an error of order dt^2 nu^2 Lap^2 m per step that is far below the
  transport's on the tested and UAV regimes (d ~ 1e-3 there).

Why not a multi-stage Runge-Kutta integrator: composing two stages makes the mass leaving
cell i depend on the velocities of the cells it passes through in the first stage, so the
Bellman minimum would no longer decouple cell by cell and the best response (hence the
exploitability) would no longer be exact. The one-step Lax-Wendroff correction keeps one
control per cell and step.
"""

from __future__ import annotations

import numba
import numpy as np

from mfg.diffusion import diffusion_factor
from mfg.grid import Grid

MAX_DIFFUSION_NUMBER = 0.25  # E = I + d Lap_h >= 0 needs 4 d <= 1
MAX_FACTOR = 2.0  # the MC slope keeps |sigma| <= 2 q, so a face value stays in [0, 2 q]


def factor_bound(courant: float) -> float:
    """g_max: the largest flux factor keeping T >= 0 when r * sum_q a_q <= courant."""
    return MAX_FACTOR if courant <= 0.0 else min(MAX_FACTOR, 1.0 / courant)


def directional_rates(vx: np.ndarray, vy: np.ndarray) -> np.ndarray:
    """(4, n, n) speeds (vx^+, vx^-, vy^+, vy^-) towards E, W, N, S; zero into a wall."""
    out = np.empty((4,) + vx.shape)
    np.maximum(vx, 0.0, out=out[0])
    np.maximum(-vx, 0.0, out=out[1])
    np.maximum(vy, 0.0, out=out[2])
    np.maximum(-vy, 0.0, out=out[3])
    out[0, -1, :] = 0.0
    out[1, 0, :] = 0.0
    out[2, :, -1] = 0.0
    out[3, :, 0] = 0.0
    return out


def flux_factors(m: np.ndarray, vx: np.ndarray, vy: np.ndarray, dt: float, h: float,
                 g_max: float, reg_speed: float) -> np.ndarray:
    """(4, n, n) factors G with which the population's second-order face fluxes are
    r a_q G_q m: G = (face flux + delta) / (donor-cell flux + delta), clipped to [0, g_max].

    The face flux for q = m a_q (east shown; the others alike): q_i + (1 - c_i) sigma_i / 2
    (sigma: the monotonised-central slope of q along x, in the flow's direction; c = r a_q)
    - (dt/2) a_q d_y(m v_y)_i (corner transport; d_y the donor cell's y divergence).

    delta = reg_speed m keeps G continuous in the population's velocity: without it G jumps
    where a velocity component changes sign (face flux / donor flux is 0/0 there), a UAV's
    incentives jump with it and the best-response iteration stalls. The flux it changes is
    at most r delta |1 - G|, O(reg_speed h) on smooth data; reg_speed = v_max / n keeps the
    scheme second order (:func:`regularisation_speed`)."""
    n = m.shape[0]
    q = np.empty((4, n, n))
    out = np.empty((4, n, n))
    _flux_factors(np.ascontiguousarray(m, dtype=float), np.ascontiguousarray(vx, dtype=float),
                  np.ascontiguousarray(vy, dtype=float), dt, h, g_max, reg_speed, q, out)
    return out


@numba.njit(cache=True)
def _mc(back: float, fwd: float) -> float:
    """Monotonised-central slope from the backward and forward differences (0 at extrema)."""
    if back * fwd <= 0.0:
        return 0.0
    mag = min(2.0 * abs(back), 2.0 * abs(fwd), 0.5 * abs(back + fwd))
    return mag if back > 0.0 else -mag


@numba.njit(cache=True)
def _flux_factors(m, vx, vy, dt, h, g_max, reg, q, out):
    n = m.shape[0]
    for i in range(n):
        for j in range(n):
            q[0, i, j] = max(vx[i, j], 0.0) * m[i, j] if i < n - 1 else 0.0
            q[1, i, j] = max(-vx[i, j], 0.0) * m[i, j] if i > 0 else 0.0
            q[2, i, j] = max(vy[i, j], 0.0) * m[i, j] if j < n - 1 else 0.0
            q[3, i, j] = max(-vy[i, j], 0.0) * m[i, j] if j > 0 else 0.0
    r = dt / h
    for i in range(n):
        for j in range(n):
            mij = m[i, j]
            # donor-cell divergences of the x and y fluxes (outflow - inflow) / h
            div_x = q[0, i, j] + q[1, i, j]
            if i > 0:
                div_x -= q[0, i - 1, j]
            if i < n - 1:
                div_x -= q[1, i + 1, j]
            div_y = q[2, i, j] + q[3, i, j]
            if j > 0:
                div_y -= q[2, i, j - 1]
            if j < n - 1:
                div_y -= q[3, i, j + 1]
            div_x /= h
            div_y /= h
            for d in range(4):
                qd = q[d, i, j]
                if qd == 0.0 or mij <= 0.0:
                    # no flow through this face: the slope of q >= 0 at its zero is 0, so the
                    # face flux is 0 and G = delta / delta = 1 (as the general case gives; an
                    # empty cell, or a negative input, gets the donor cell's G = 1 too)
                    out[d, i, j] = 1.0
                    continue
                if d < 2:  # x faces: slope along x; the corner term uses the y divergence
                    inner = 0 < i < n - 1
                    back = qd - q[d, i - 1, j] if inner else 0.0
                    fwd = q[d, i + 1, j] - qd if inner else 0.0
                    cross = div_y
                else:
                    inner = 0 < j < n - 1
                    back = qd - q[d, i, j - 1] if inner else 0.0
                    fwd = q[d, i, j + 1] - qd if inner else 0.0
                    cross = div_x
                slope = _mc(back, fwd) if inner else 0.0
                speed = qd / mij
                delta = reg * mij
                sign = 1.0 if d % 2 == 0 else -1.0  # east/north faces downstream of +slope
                face = qd + sign * 0.5 * (1.0 - r * speed) * slope - 0.5 * dt * speed * cross
                g = (face + delta) / (qd + delta)
                out[d, i, j] = min(max(g, 0.0), g_max)


def regularisation_speed(speed: float, n: int) -> float:
    """reg_speed of :func:`flux_factors`: the speed scale (v_max) over the cells per side.
    (Measured: v_max / sqrt(n) doubles the L1 error at n = 128 and drops the order to 1.5;
    v_max / n leaves both as without regularisation.)"""
    return speed / n


def transport_coefficients(vx: np.ndarray, vy: np.ndarray, r: float, g: np.ndarray
                           ) -> np.ndarray:
    """(4, n, n) shares r a_q G_q of a cell's mass leaving through E, W, N, S."""
    out = directional_rates(vx, vy)
    out *= r
    out *= g
    return out


def transport(m: np.ndarray, coef: np.ndarray) -> np.ndarray:
    """T m: each cell keeps 1 - sum_q coef_q of its mass and sends coef_q through face q."""
    out = np.empty(m.shape)
    _transport(np.ascontiguousarray(m, dtype=float), np.ascontiguousarray(coef), out)
    return out


@numba.njit(cache=True)
def _transport(m, coef, out):
    n = m.shape[0]
    for i in range(n):
        for j in range(n):
            out[i, j] = m[i, j] * (1.0 - coef[0, i, j] - coef[1, i, j] - coef[2, i, j]
                                   - coef[3, i, j])
    for i in range(n):
        for j in range(n):
            if i > 0:
                out[i, j] += coef[0, i - 1, j] * m[i - 1, j]
            if i < n - 1:
                out[i, j] += coef[1, i + 1, j] * m[i + 1, j]
            if j > 0:
                out[i, j] += coef[2, i, j - 1] * m[i, j - 1]
            if j < n - 1:
                out[i, j] += coef[3, i, j + 1] * m[i, j + 1]


class Stepper:
    """m^{k+1} = E T(v; G(population)) m^k without a temporary per step: the flux factors,
    the transport coefficients, the transport and (explicit) diffusion in one compiled call
    into buffers allocated once per grid. The same arithmetic, in the same order, as
    :func:`flux_factors`, :func:`transport_coefficients`, :func:`transport` and
    :func:`diffuse` (tested equal); a backward Euler diffusion is applied after it."""

    def __init__(self, n: int, h: float, dt: float, nu: float, g_max: float, reg_speed: float):
        self.h, self.dt, self.g_max, self.reg = h, dt, g_max, reg_speed
        d = dt * nu / (h * h)
        self.d = d if d <= MAX_DIFFUSION_NUMBER else -1.0  # < 0: diffusion left to `implicit`
        self.implicit = None if d <= MAX_DIFFUSION_NUMBER else make_diffusion(n, h, dt, nu)
        self.q, self.g, self.coef = (np.empty((4, n, n)) for _ in range(3))
        self.moved = np.empty((n, n))

    def __call__(self, m, vx, vy, out, population=None) -> None:
        """out[...] = the step of m under (vx, vy), with the factors of ``population`` =
        (m, vx, vy) (default: m, vx, vy themselves). Arrays C-contiguous float64 (n, n)."""
        pm, pvx, pvy = (m, vx, vy) if population is None else population
        _step(pm, pvx, pvy, m, vx, vy, self.dt, self.h, self.g_max, self.reg, self.d, self.q,
              self.g, self.coef, self.moved, out)
        if self.implicit is not None:
            out[...] = self.implicit(self.moved)


@numba.njit(cache=True)
def _step(pm, pvx, pvy, m, vx, vy, dt, h, g_max, reg, d, q, g, coef, moved, out):
    _flux_factors(pm, pvx, pvy, dt, h, g_max, reg, q, g)
    n = m.shape[0]
    r = dt / h
    for i in range(n):
        for j in range(n):
            # (rate * r) * G, the order of transport_coefficients (bit-identical results)
            coef[0, i, j] = (max(vx[i, j], 0.0) * r) * g[0, i, j] if i < n - 1 else 0.0
            coef[1, i, j] = (max(-vx[i, j], 0.0) * r) * g[1, i, j] if i > 0 else 0.0
            coef[2, i, j] = (max(vy[i, j], 0.0) * r) * g[2, i, j] if j < n - 1 else 0.0
            coef[3, i, j] = (max(-vy[i, j], 0.0) * r) * g[3, i, j] if j > 0 else 0.0
    _transport(m, coef, moved)
    if d >= 0.0:
        _diffuse(moved, d, out)


def transport_adjoint(w: np.ndarray, coef: np.ndarray) -> np.ndarray:
    """T^T w: w_i + sum_q coef_q,i (w_neighbour(q) - w_i)."""
    out = w.copy()
    out[:-1, :] += coef[0, :-1, :] * (w[1:, :] - w[:-1, :])
    out[1:, :] += coef[1, 1:, :] * (w[:-1, :] - w[1:, :])
    out[:, :-1] += coef[2, :, :-1] * (w[:, 1:] - w[:, :-1])
    out[:, 1:] += coef[3, :, 1:] * (w[:, :-1] - w[:, 1:])
    return out


def diffuse(x: np.ndarray, d: float) -> np.ndarray:
    """E x = x + d Lap_h x with zero flux through the walls (symmetric: E^T = E)."""
    out = np.empty(x.shape)
    _diffuse(np.ascontiguousarray(x, dtype=float), d, out)
    return out


@numba.njit(cache=True)
def _diffuse(x, d, out):
    n = x.shape[0]
    for i in range(n):
        for j in range(n):
            acc = 0.0
            if i > 0:
                acc += x[i - 1, j] - x[i, j]
            if i < n - 1:
                acc += x[i + 1, j] - x[i, j]
            if j > 0:
                acc += x[i, j - 1] - x[i, j]
            if j < n - 1:
                acc += x[i, j + 1] - x[i, j]
            out[i, j] = x[i, j] + d * acc


def make_diffusion(n: int, h: float, dt: float, nu: float):
    """The diffusion E as x (n, n) -> E x: explicit for d <= 1/4, else backward Euler."""
    d = dt * nu / (h * h)
    if d <= MAX_DIFFUSION_NUMBER:
        return lambda x: diffuse(x, d)
    solve_b = diffusion_factor(Grid(n, n * h), np.sqrt(2.0 * nu), dt)
    return lambda x: solve_b(np.ravel(x)).reshape(n, n)
