"""Grid operators: the Laplacian conserves mass, is symmetric, and is second-order accurate."""

import numpy as np
import pytest

from mfg.grid import Grid
from mfg.runs.config import UserInputError


def test_laplacian_columns_sum_to_zero_and_symmetric():
    g = Grid(9, 3.0)
    lap = g.laplacian
    assert np.max(np.abs(np.asarray(lap.sum(axis=0)))) < 1e-12 / g.h**2
    assert abs(lap - lap.T).max() == 0.0


def test_laplacian_second_order_on_a_neumann_mode():
    """cos(pi x/L) cos(2 pi y/L) has zero normal derivative on the walls: an eigenfunction."""
    errs, hs = [], []
    for n in (16, 32, 64):
        g = Grid(n, 2.0)
        X, Y = g.centres
        k2 = (np.pi / 2.0) ** 2 + (2 * np.pi / 2.0) ** 2
        f = np.cos(np.pi * X / 2.0) * np.cos(2 * np.pi * Y / 2.0)
        errs.append(np.max(np.abs(g.laplacian @ f.ravel() + k2 * f.ravel())))
        hs.append(g.h)
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert abs(slope - 2.0) < 0.2


def test_cell_average_integrates_a_density():
    g = Grid(20, 1.0)
    avg = g.cell_average(lambda x, y: 6.0 * x * y**2 / 1.0)  # integral over the unit square: 1
    assert g.mass(avg) == pytest.approx(1.0, rel=1e-13)


@pytest.mark.parametrize("n", [0, 3, 2.5])
def test_too_small_grid_refused(n):
    with pytest.raises(UserInputError, match="n >= 4"):
        Grid(n, 1.0)
