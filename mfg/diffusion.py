"""The implicit diffusion half-step  B = I - dt (sigma^2/2) Lap,  factorised once.

Both transports of :mod:`mfg.fpk` (donor cell and :mod:`mfg.muscl`) split a step into the
explicit transport and this implicit diffusion, so the factor lives below both of them.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mfg.grid import Grid


def diffusion_factor(grid: Grid, sigma: float, dt: float) -> Callable[[np.ndarray], np.ndarray]:
    """Factorise B = I - dt (sigma^2/2) Lap once; return the solve b -> B^{-1} b.

    Symmetric ordering and no pivoting keep the LU factors M-matrices, so a solve of a
    non-negative right-hand side has no cancellation and stays non-negative."""
    nu = 0.5 * sigma * sigma
    B = (sp.identity(grid.size, format="csc") - (dt * nu) * grid.laplacian).tocsc()
    lu = spla.splu(B, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                   options={"SymmetricMode": True})
    return lu.solve
