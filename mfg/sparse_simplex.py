"""The candidate program of :mod:`mfg.sparse_program` (max sum pi w over candidate arcs, row
sums <= supply, column sums <= cap) by POT's sparse network simplex, one group of connected
components at a time, and in a round of the arc generation only the components it changed.

Why: the candidates' graph (rows and bins, an arc an edge) splits into components that share
no constraint, so the program is theirs side by side, exactly, and the network simplex's cost
grows faster than its size. A round of the arc generation adds arcs near a few prices that
moved (at 14 km a cold slot took 7 rounds); a component that gained no arc is a component of
the last round's graph (arcs are only added), whose optimal flow and prices stand, so only the
components with a new arc are solved again (900 simplex calls re-solved every component of a
cold 14 km iteration, 26 of its 52 s).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from mfg.assignment_program import EMD_MAX_ITER, pot

GROUP_ARCS = 50_000  # arcs per call of the simplex where the program splits into components


def network_simplex(rows, col, w, supply, cap):
    """(flow per arc, psi per column) of the program on the arcs (rows, col): POT's sparse
    network simplex with the dummy row (unused capacity) and column (idle supply)."""
    n_rows, n_cols = len(supply), len(cap)
    src = np.concatenate([rows, np.arange(n_rows), np.full(n_cols, n_rows), [n_rows]])
    dst = np.concatenate([col, np.full(n_rows, n_cols), np.arange(n_cols), [n_cols]])
    cost = np.concatenate([-w, np.zeros(n_rows + n_cols + 1)])
    a = np.append(supply, cap.sum())
    b = np.append(cap, supply.sum())
    M = sp.coo_array((cost, (src, dst)), shape=(n_rows + 1, n_cols + 1))
    G, log = pot().emd(a, b, M, log=True, numItermax=EMD_MAX_ITER)
    if log.get("warning"):
        raise RuntimeError(f"assignment program not solved: {log['warning']}")
    flow = np.asarray(sp.csr_array(G)[rows, col]).ravel()  # 0 off the support
    u, v = log["u"], log["v"]
    # reduced costs c - u - v >= 0; the dummy row's arcs (unused capacity) price at zero
    return flow, np.maximum(-(u[-1] + v[:-1]), 0.0)


def solve_components(rows: np.ndarray, bins: np.ndarray, w: np.ndarray, supply: np.ndarray,
                     cap: np.ndarray, n_bins: int,
                     known: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(flow per arc, psi per bin) of the program on the candidate arcs, a bin without one
    being no column (price 0). ``known``: (fresh (arcs,), flow (arcs,), psi (n_bins,)) the
    last round's solution on the arcs not ``fresh``; a component without a fresh arc keeps
    it (module docstring)."""
    n_rows = len(supply)
    used = np.flatnonzero(np.bincount(bins, minlength=n_bins))  # a bin with no arc: no column
    col = np.searchsorted(used, bins)
    graph = sp.coo_array((np.ones(len(rows)), (rows, n_rows + col)),
                         shape=(n_rows + len(used), n_rows + len(used)))
    _, label = connected_components(graph, directed=False)
    arc_label = label[rows]
    if known is None:
        flow, psi = np.zeros(len(rows)), np.zeros(n_bins)
        solve = np.arange(len(rows))
    else:
        fresh, flow, psi = known
        dirty = np.zeros(label.max(initial=0) + 1, bool)
        dirty[arc_label[fresh]] = True
        solve = np.flatnonzero(dirty[arc_label])
        flow, psi = flow.copy(), psi.copy()
        psi[np.bincount(bins, minlength=n_bins) == 0] = 0.0  # no arc: no column
    group = _groups(arc_label[solve], GROUP_ARCS)
    solve = solve[np.argsort(group, kind="stable")]  # by group, each in the arcs' order
    ends = np.searchsorted(np.sort(group), np.arange(group.max(initial=-1) + 2))
    for lo, hi in zip(ends[:-1], ends[1:], strict=True):
        arcs = solve[lo:hi]
        r_in, c_in = _distinct(rows[arcs]), _distinct(col[arcs])
        f, p = network_simplex(np.searchsorted(r_in, rows[arcs]),
                               np.searchsorted(c_in, col[arcs]), w[arcs], supply[r_in],
                               cap[used[c_in]])
        flow[arcs] = f
        psi[used[c_in]] = p
    return flow, psi


def _distinct(x: np.ndarray) -> np.ndarray:
    """The sorted distinct values of ``x`` (by a sort: numpy's hashed unique took 0.4 s on
    300,000 arcs)."""
    x = np.sort(x)
    return x[np.concatenate([[True], x[1:] != x[:-1]])]


def _groups(arc_label: np.ndarray, most: int) -> np.ndarray:
    """Each arc's group: the connected components (``arc_label``) packed in order into
    groups of about ``most`` arcs (one call of the simplex each)."""
    if not len(arc_label):
        return np.zeros(0, np.int64)
    comp_arcs = np.bincount(arc_label)
    has = comp_arcs > 0
    cut = np.cumsum(comp_arcs)[has] // max(most, 1)  # non-decreasing: numbered in order
    group_of_comp = np.zeros(len(comp_arcs), np.int64)
    group_of_comp[has] = np.cumsum(np.concatenate([[False], cut[1:] != cut[:-1]]))
    return group_of_comp[arc_label]
