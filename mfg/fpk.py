"""Fokker-Planck-Kolmogorov equation  dm/dt + div(m v) - (sigma^2/2) Lap m = 0, zero wall flux.

The schemes (``transport``) are the entries of :data:`mfg.transport.TRANSPORTS`; their steps are
in :mod:`mfg.fpk_steps` (implicit and explicit donor cell, muscl). This module compiles the
configured one (:func:`make_fpk`) and solves the FPK from checked inputs (:func:`solve_fpk`).
"""

from __future__ import annotations

import numpy as np

from mfg.grid import Grid
from mfg.runs.config import UserInputError
from mfg.transport import transport_scheme


def make_fpk(grid: Grid, sigma: float, dt: float, transport: str = "explicit",
             v_max: float | None = None):
    """Compile the FPK on ``grid`` (factorisation or sweeps set up once); return
    solve(m0, vx, vy) -> m (T+1, n, n). ``v_max`` (muscl): the speed bound of every admissible
    control, which fixes the flux factors' bound; without it the bound is taken from the
    field's own Courant number."""
    return transport_scheme(transport).fpk(grid, sigma, dt, v_max)


def _check_inputs(m0: np.ndarray, vx: np.ndarray, vy: np.ndarray, length: float, sigma: float,
                  dt: float) -> Grid:
    m0, vx, vy = np.asarray(m0), np.asarray(vx), np.asarray(vy)
    if m0.ndim != 2 or m0.shape[0] != m0.shape[1]:
        raise UserInputError(f"m0 must have shape (n, n), got {m0.shape}")
    n = m0.shape[0]
    if vx.ndim != 3 or vx.shape[1:] != (n, n) or vy.shape != vx.shape:
        raise UserInputError(f"vx and vy must have shape (T, {n}, {n}), got {vx.shape} and"
                             f" {vy.shape}")
    if not (np.isfinite(dt) and dt > 0):
        raise UserInputError(f"dt = {dt!r} must be a positive number")
    if not (np.isfinite(sigma) and sigma >= 0):
        raise UserInputError(f"sigma = {sigma!r} must be >= 0")
    grid = Grid(n, float(length))
    if not np.all(np.isfinite(m0)) or np.any(m0 < 0):
        raise UserInputError("m0 must be finite and non-negative")
    mass = grid.mass(m0)
    if abs(mass - 1.0) > 1e-9:
        raise UserInputError(f"m0 must be a density with m0.sum() * h**2 == 1, got {mass:.12g}")
    return grid


def solve_fpk(m0: np.ndarray, vx: np.ndarray, vy: np.ndarray, *, length: float, sigma: float,
              dt: float, transport: str = "explicit") -> np.ndarray:
    """Solve the FPK on [0, length]^2 from m0 under the velocity field (vx, vy) (m/s).

    ``m0`` (n, n) with ``m0.sum() * h**2 == 1``; ``vx, vy`` (T, n, n) cell-centred; returns
    (T+1, n, n). With ``transport="explicit"`` or ``"muscl"`` it refuses (UserInputError) a
    time step above ``h / max(|vx| + |vy|)``; ``"implicit"`` takes any dt."""
    grid = _check_inputs(m0, vx, vy, length, sigma, dt)
    return make_fpk(grid, sigma, dt, transport)(np.asarray(m0, dtype=float),
                                                np.asarray(vx, dtype=float),
                                                np.asarray(vy, dtype=float))
