"""Distances between two densities on the same cell-centred n×n grid of [0, L]².

Densities are cell averages normalised so that Σ m h² = 1 (h = L / n), as the PDE solver
stores them. L1 is Σ |m₁ − m₂| h² (twice the total-variation distance, in [0, 2]); W1 is the
exact Wasserstein-1 (earth mover's) distance between the two cell-mass distributions with
Euclidean ground cost between cell centres, in metres, solved by POT's network simplex.
"""

from __future__ import annotations

import numpy as np
import ot

from mfg.runs.config import UserInputError


def cell_centres(n: int, length: float) -> np.ndarray:
    """(n², 2) centres of the cells in row-major (x index first) order."""
    h = length / n
    c = (np.arange(n) + 0.5) * h
    x, y = np.meshgrid(c, c, indexing="ij")
    return np.stack([x.ravel(), y.ravel()], axis=1)


def _masses(m: np.ndarray, length: float) -> np.ndarray:
    n = m.shape[-1]
    return m.reshape(-1) * (length / n) ** 2


def check_same_grid(a: np.ndarray, b: np.ndarray, names: tuple[str, str] = ("a", "b")) -> None:
    """Refuse two densities on different grids (one-line error naming both shapes)."""
    if a.shape != b.shape:
        raise UserInputError(f"grids differ: {names[0]} has shape {a.shape}, {names[1]} has"
                             f" shape {b.shape}")


def l1_distance(a: np.ndarray, b: np.ndarray, length: float) -> float:
    """Σ |a − b| h² for two (n, n) densities."""
    check_same_grid(a, b)
    return float(np.abs(_masses(a, length) - _masses(b, length)).sum())


def make_w1(n: int, length: float):
    """Closure (a, b) -> W1 for (n, n) densities; the ground-cost matrix is built once."""
    centres = cell_centres(n, length)
    cost = ot.dist(centres, centres, metric="euclidean")

    def w1(a: np.ndarray, b: np.ndarray) -> float:
        check_same_grid(a, b)
        pa, pb = _masses(a, length), _masses(b, length)
        # Round-off in the normalisation must not make the two totals differ for the solver.
        pa, pb = pa / pa.sum(), pb / pb.sum()
        return float(ot.emd2(pa, pb, cost, numItermax=10_000_000))

    return w1


def distances_over_time(a: np.ndarray, b: np.ndarray, length: float, progress=None
                        ) -> tuple[np.ndarray, np.ndarray]:
    """(L1, W1) per time step for (T+1, n, n) density histories; ``progress(1)`` after each
    step's exact W1 (the slow part: one transport problem per step)."""
    check_same_grid(a, b)
    w1 = make_w1(a.shape[-1], length)
    l1 = np.array([l1_distance(x, y, length) for x, y in zip(a, b, strict=True)])
    w = []
    for x, y in zip(a, b, strict=True):
        w.append(w1(x, y))
        if progress is not None:
            progress(1)
    return l1, np.array(w)


def sampling_floor(pde: np.ndarray, samples: int, length: float,
                   rng: np.random.Generator, progress=None) -> tuple[np.ndarray, np.ndarray]:
    """(L1, W1) per time between the PDE density and a histogram of ``samples`` points drawn
    from it: the distances a perfect simulator would show with that many UAV positions."""
    n = pde.shape[-1]
    h2 = (length / n) ** 2
    draws = []
    for m in pde:
        p = np.clip(m.reshape(-1) * h2, 0.0, None)
        counts = rng.multinomial(samples, p / p.sum())
        draws.append(counts.reshape(n, n) / (samples * h2))
    return distances_over_time(np.stack(draws), pde, length, progress)
