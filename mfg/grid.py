"""Cell-centred n x n finite-volume grid on [0, L]^2 with reflecting (zero-flux) walls.

Arrays on the grid have shape (n, n), axis 0 is x and axis 1 is y; flattened vectors use C
order (index ix * n + iy), so the x operators are ``kron(D, I)`` and the y ones ``kron(I, D)``.
Densities are cell averages normalised with the cell area: ``m.sum() * h**2 == 1``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from mfg.runs.config import UserInputError

MIN_CELLS = 4  # below this a wall touches every cell and the differences mean nothing


@dataclass(frozen=True)
class Grid:
    """The grid: ``n`` cells per side on [0, length]^2."""

    n: int
    length: float

    def __post_init__(self) -> None:
        if int(self.n) != self.n or self.n < MIN_CELLS:
            raise UserInputError(f"grid size n = {self.n!r} is too small: allowed n >= {MIN_CELLS}")
        if not (np.isfinite(self.length) and self.length > 0):
            raise UserInputError(f"grid length = {self.length!r} must be a positive number")

    @property
    def h(self) -> float:
        return self.length / self.n

    @property
    def size(self) -> int:
        return self.n * self.n

    @cached_property
    def centres_1d(self) -> np.ndarray:
        return (np.arange(self.n) + 0.5) * self.h

    @cached_property
    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """(X, Y), each (n, n), the cell centres."""
        return np.meshgrid(self.centres_1d, self.centres_1d, indexing="ij")

    @cached_property
    def points(self) -> np.ndarray:
        """(n*n, 2) cell centres in flattened order."""
        X, Y = self.centres
        return np.column_stack([X.ravel(), Y.ravel()])

    @cached_property
    def laplacian(self) -> sp.csc_matrix:
        """Five-point Laplacian with zero-flux walls (a wall face carries no flux), built once.

        Its columns sum to zero, so ``I - dt*nu*laplacian`` keeps the total mass exactly."""
        d1 = neumann_second_difference(self.n, self.h)
        eye = sp.identity(self.n, format="csr")
        return (sp.kron(d1, eye) + sp.kron(eye, d1)).tocsc()

    def mass(self, m: np.ndarray) -> float:
        """Total mass sum(m) h^2 of a density (any leading axes summed last two)."""
        return float(np.sum(m) * self.h**2)

    def cell_average(self, density, quad: int = 4) -> np.ndarray:
        """Cell averages of a function of (x, y) by ``quad``-point Gauss-Legendre per axis
        (exact solutions in tests are compared with cell averages, not point values)."""
        g, w = np.polynomial.legendre.leggauss(quad)
        out = np.zeros((self.n, self.n))
        X, Y = self.centres
        for gi, wi in zip(g, w, strict=True):
            for gj, wj in zip(g, w, strict=True):
                out += 0.25 * wi * wj * density(X + 0.5 * self.h * gi, Y + 0.5 * self.h * gj)
        return out


def neumann_second_difference(n: int, h: float) -> sp.csr_matrix:
    """1-D second difference on n cells with zero-flux end faces."""
    main = -2.0 * np.ones(n)
    main[0] = main[-1] = -1.0
    off = np.ones(n - 1)
    return sp.diags([off, main, off], [-1, 0, 1], format="csr") / (h * h)


def bilinear(field: np.ndarray, centres: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of a cell-centred (n, n) field at points (..., 2); constant
    beyond the outermost centres (the half cell next to each wall)."""
    h = centres[1] - centres[0]
    n = len(centres)
    f = np.clip((pts - centres[0]) / h, 0.0, n - 1.0)
    i = np.minimum(f.astype(np.int64), n - 2)
    w = f - i
    ix, iy, wx, wy = i[..., 0], i[..., 1], w[..., 0], w[..., 1]
    return ((1 - wx) * (1 - wy) * field[ix, iy] + wx * (1 - wy) * field[ix + 1, iy]
            + (1 - wx) * wy * field[ix, iy + 1] + wx * wy * field[ix + 1, iy + 1])
