"""Density distances on cases with known answers."""

import numpy as np
import pytest

from compare.evaluation.density import bin_positions
from compare.evaluation.metrics import distances_over_time, l1_distance, make_w1
from mfg.runs.config import UserInputError

N, L = 16, 160.0  # h = 10 m
H = L / N


def point_mass(i, j):
    m = np.zeros((N, N))
    m[i, j] = 1.0 / H**2
    return m


def smooth():
    """A Gaussian bump at (50, 50) m, std 8 m: no mass within 70 m of the far walls."""
    x = (np.arange(N) + 0.5) * H
    X, Y = np.meshgrid(x, x, indexing="ij")
    m = np.exp(-((X - 50) ** 2 + (Y - 50) ** 2) / (2 * 8.0**2))
    return m / (m.sum() * H**2)


def test_identical_densities_are_at_distance_zero():
    m = smooth()
    assert l1_distance(m, m, L) == 0.0
    assert make_w1(N, L)(m, m) == pytest.approx(0.0, abs=1e-9)


def test_point_masses_w1_is_their_distance_and_l1_is_two():
    a, b = point_mass(2, 3), point_mass(7, 15)
    assert make_w1(N, L)(a, b) == pytest.approx(H * np.hypot(5, 12), rel=1e-12)
    assert l1_distance(a, b, L) == pytest.approx(2.0)


def test_shifted_density_has_w1_equal_to_the_shift():
    """A translation moves every bit of mass by the same vector: W1 is its length."""
    a = smooth()
    b = np.zeros_like(a)
    b[3:, 4:] = a[:-3, :-4]  # shift by (3, 4) cells; a has no mass near the far walls
    assert b.sum() * H**2 == pytest.approx(1.0, abs=1e-9)
    assert make_w1(N, L)(a, b) == pytest.approx(5 * H, rel=1e-6)


def test_binning_normalises_and_places_points():
    pts = np.array([[1.0, 1.0], [159.99, 0.0], [160.0, 160.0], [15.0, 5.0]])
    m = bin_positions(pts, N, L)
    assert m.sum() * H**2 == pytest.approx(1.0)
    assert m[0, 0] == m[15, 0] == m[15, 15] == m[1, 0] == pytest.approx(0.25 / H**2)


def test_mismatched_grids_are_refused_naming_both():
    with pytest.raises(UserInputError, match=r"shape \(16, 16\).*shape \(8, 8\)"):
        l1_distance(np.ones((N, N)), np.ones((8, 8)), L)
    with pytest.raises(UserInputError):
        distances_over_time(np.ones((3, N, N)), np.ones((4, N, N)), L)
