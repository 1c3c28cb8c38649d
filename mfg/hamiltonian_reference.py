"""A hand-written compiled (numba) kernel of the Hamiltonian of
:func:`mfg.hamiltonian.hamiltonian_function`: the yardstick the CasADi-generated kernel is timed
against (``benchmarks/mfg_bench.py``) and checked equal to (``tests/test_hjb.py``). Not used
by the solver: CasADi stays the source."""

from __future__ import annotations

import math

import numba
import numpy as np

_TINY = 1e-200  # as in mfg.hjb: |b| = sqrt(b.b + tiny)


@numba.njit(cache=True)
def reference_grid_hamiltonian(p: np.ndarray, c: np.ndarray, f: np.ndarray, vmax: float,
                               out: np.ndarray) -> None:
    """out (N, 7) = (H, dH/dp (4), vx, vy) per cell for p (N, 4), c, f (N,)."""
    for i in range(c.shape[0]):
        p0, p1, p2, p3 = p[i, 0], p[i, 1], p[i, 2], p[i, 3]
        ci = c[i]
        east, west = max(-p0, 0.0), max(p1, 0.0)
        north, south = max(-p2, 0.0), max(p3, 0.0)
        bx = -east if east >= west else west
        by = -north if north >= south else south
        scale = min(1.0, ci * vmax / math.sqrt(bx * bx + by * by + _TINY))
        vx = -bx / ci * scale
        vy = -by / ci * scale
        out[i, 0] = (0.5 * ci * (vx * vx + vy * vy) + f[i] + max(vx, 0.0) * p0
                     + min(vx, 0.0) * p1 + max(vy, 0.0) * p2 + min(vy, 0.0) * p3)
        # envelope theorem: dH/dp is the minimiser's transport coefficients
        out[i, 1] = max(vx, 0.0)
        out[i, 2] = min(vx, 0.0)
        out[i, 3] = max(vy, 0.0)
        out[i, 4] = min(vy, 0.0)
        out[i, 5] = vx
        out[i, 6] = vy
