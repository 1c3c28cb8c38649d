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
  (an M-matrix's inverse, :func:`mfg.fpk.diffusion_factor`). Both are symmetric (E^T = E) and
  first order in time, with an error of order dt^2 nu^2 Lap^2 m per step that is far below the
  transport's on the tested and UAV regimes (d ~ 1e-3 there).

Why not a multi-stage Runge-Kutta integrator: composing two stages makes the mass leaving
cell i depend on the velocities of the cells it passes through in the first stage, so the
Bellman minimum would no longer decouple cell by cell and the best response (hence the
exploitability) would no longer be exact. The one-step Lax-Wendroff correction keeps one
control per cell and step.
"""

from __future__ import annotations

import numpy as np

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


def mc_slope(q: np.ndarray, axis: int) -> np.ndarray:
    """Monotonised-central limited slope of q along ``axis`` (per cell width); zero in the
    first and last cells and at extrema, where the limiter clips to first order."""
    s = np.zeros_like(q)
    qa = np.moveaxis(q, axis, 0)
    sa = np.moveaxis(s, axis, 0)
    back = qa[1:-1] - qa[:-2]
    fwd = qa[2:] - qa[1:-1]
    same = back * fwd > 0.0
    mag = np.minimum(np.minimum(2.0 * np.abs(back), 2.0 * np.abs(fwd)),
                     0.5 * np.abs(back + fwd))
    sa[1:-1] = np.where(same, np.sign(back) * mag, 0.0)
    return s


def donor_divergence(q: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """First-order divergences of the x and y fluxes of the flux densities q (4, n, n):
    (outflow - inflow) / h per cell, the donor cell's."""
    dx = q[0] + q[1]
    dx[1:, :] -= q[0, :-1, :]
    dx[:-1, :] -= q[1, 1:, :]
    dy = q[2] + q[3]
    dy[:, 1:] -= q[2, :, :-1]
    dy[:, :-1] -= q[3, :, 1:]
    return dx / h, dy / h


def flux_factors(m: np.ndarray, vx: np.ndarray, vy: np.ndarray, dt: float, h: float,
                 g_max: float, reg_speed: float) -> np.ndarray:
    """(4, n, n) factors G with which the population's second-order face fluxes are
    r a_q G_q m: G = (face flux + delta) / (donor-cell flux + delta), clipped to [0, g_max].

    delta = reg_speed m keeps G continuous in the population's velocity: without it G jumps
    where a velocity component changes sign (face flux / donor flux is 0/0 there), a UAV's
    incentives jump with it and the best-response iteration stalls. The flux it changes is
    at most r delta |1 - G|, O(reg_speed h) on smooth data; reg_speed = v_max h / L keeps the
    scheme second order (:func:`regularisation_speed`)."""
    a = directional_rates(vx, vy)
    q = a * m
    courant = a * (dt / h)
    div_x, div_y = donor_divergence(q, h)
    face = np.empty_like(q)
    face[0] = q[0] + 0.5 * (1.0 - courant[0]) * mc_slope(q[0], 0) - 0.5 * dt * a[0] * div_y
    face[1] = q[1] - 0.5 * (1.0 - courant[1]) * mc_slope(q[1], 0) - 0.5 * dt * a[1] * div_y
    face[2] = q[2] + 0.5 * (1.0 - courant[2]) * mc_slope(q[2], 1) - 0.5 * dt * a[2] * div_x
    face[3] = q[3] - 0.5 * (1.0 - courant[3]) * mc_slope(q[3], 1) - 0.5 * dt * a[3] * div_x
    delta = reg_speed * m
    moving = q + delta > 0.0
    g = np.ones_like(q)
    np.divide(face + delta, q + delta, out=g, where=moving)
    return np.clip(g, 0.0, g_max, out=g)


def regularisation_speed(speed: float, n: int) -> float:
    """reg_speed of :func:`flux_factors`: the speed scale (v_max) over the cells per side."""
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
    flux = coef * m
    out = m - flux.sum(axis=0)
    out[1:, :] += flux[0, :-1, :]
    out[:-1, :] += flux[1, 1:, :]
    out[:, 1:] += flux[2, :, :-1]
    out[:, :-1] += flux[3, :, 1:]
    return out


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
    if d == 0.0:
        return x.copy()
    out = x.copy()
    dx = d * (x[1:, :] - x[:-1, :])
    out[:-1, :] += dx
    out[1:, :] -= dx
    dy = d * (x[:, 1:] - x[:, :-1])
    out[:, :-1] += dy
    out[:, 1:] -= dy
    return out


def make_diffusion(n: int, h: float, dt: float, nu: float):
    """The diffusion E as x (n, n) -> E x: explicit for d <= 1/4, else backward Euler."""
    d = dt * nu / (h * h)
    if d <= MAX_DIFFUSION_NUMBER:
        return lambda x: diffuse(x, d)
    from mfg.fpk import diffusion_factor
    from mfg.grid import Grid

    solve_b = diffusion_factor(Grid(n, n * h), np.sqrt(2.0 * nu), dt)
    return lambda x: solve_b(np.ravel(x)).reshape(n, n)
