"""The slot's assignment program over the arcs in radio range (docs/performance.md, "(i)"):
the program of :mod:`mfg.assignment_program`, max sum pi w s.t. row sums <= supply, column
sums <= cap, pi >= 0, with the same optimum and the same least prices, solved on a sparse
set of arcs by arc generation.

Why: on a city the program's rows are the assignment blocks and its columns the classes'
bins, and a block reaches only the classes within radio range (p_link above 1e-12 of its top
within 2.7 km, 8% of a 7 km city's at 1%), yet the dense network simplex works on every
(block, bin) pair: one Nash iteration of the city did not finish in 11 minutes. Here the
arcs are given implicitly, each row's links to the classes (``LinkRows``) times each class's
live bins' removable ages (``ClassBins``), and the network simplex (POT's sparse ``ot.emd``,
LEMON) runs on a candidate subset:

1. the candidates: the arcs the previous solve of this slot used (a warm start: the
   equilibrium iteration re-solves each slot on a nearby density), else each row's heaviest
   arcs, enough to hold twice its supply; on a large field (rows in tiles) a cold start keeps
   them to the row's tile and solves the tiles' program (steps 2-3 priced within the tiles)
   first, its support the candidates (:mod:`mfg.sparse_start`);
2. solve on the candidates, one group of connected components at a time and only those
   that gained an arc (:mod:`mfg.sparse_simplex`: a dummy row and column take the unused
   capacity and the idle supply at zero weight, so every candidate set is feasible); a bin
   with no candidate arc is no column (unsaturated: price 0);
3. price every arc of the full program with the duals (psi from the simplex, phi its
   c-transform on the candidates): an arc whose reduced weight w - phi - psi exceeds
   :data:`mfg.assignment_program.REDUCED_WEIGHT_TOL` joins the candidates, back to 2; none:
   the plan is optimal for the full program;
4. the least optimal prices (:func:`mfg.assignment_program.minimal_prices`' conditions on the
   candidates' arcs, by Bellman-Ford rounds over arcs), priced against the full program
   the same way (an arc they violate joins the candidates and the rounds rerun; the plan
   stays optimal).

The result is the full program's optimum and least prices: tested against the dense program
(tests/test_sparse_program.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from mfg.assignment_program import REDUCED_WEIGHT_TOL
from mfg.sparse_simplex import solve_components
from mfg.sparse_start import class_tiles, start_arcs

START_CAPACITY = 2.0  # the first candidates of a row hold this many times its supply
MOST_ENTERING = 32  # classes whose arcs enter a row's candidates per round: the most violated


@dataclass(frozen=True)
class LinkRows:
    """Each row's (block's) links to the classes it reaches: CSR ``ptr`` (rows + 1),
    ``cls`` and ``p`` (> 0)."""

    ptr: np.ndarray
    cls: np.ndarray
    p: np.ndarray

    @property
    def rows(self) -> int:
        return len(self.ptr) - 1


@dataclass(frozen=True)
class ClassBins:
    """Each class's live bins (the program's columns): bins ``ptr[j]:ptr[j+1]`` belong to
    class j, with ``removable`` age (>= 0) and capacity ``cap``."""

    ptr: np.ndarray
    removable: np.ndarray
    cap: np.ndarray

    @property
    def size(self) -> int:
        return len(self.cap)

    def top(self) -> np.ndarray:
        """(M,) each class's largest removable age (0 where it has no bin)."""
        counts = np.diff(self.ptr)
        out = np.zeros(len(counts))
        has = counts > 0
        out[has] = np.maximum.reduceat(self.removable, self.ptr[:-1][has]) if has.any() else 0
        return out


@dataclass(frozen=True)
class SparsePlan:
    """The program's solution: the arcs of its support (``row``, ``bin``, link ``p``, flow
    ``flow`` > 0) and every bin's least price ``psi``; ``candidates`` (row, bin) the final
    candidate arcs (the next solve's warm start)."""

    row: np.ndarray
    bin: np.ndarray
    p: np.ndarray
    flow: np.ndarray
    psi: np.ndarray
    candidates: tuple[np.ndarray, np.ndarray]

    def objective(self, removable: np.ndarray) -> float:
        return float(np.sum(self.flow * self.p * removable[self.bin]))


@numba.njit(cache=True)
def _by_removable(bptr, removable):
    """Each class's bins by falling removable age (flat, in the classes' ranges)."""
    order = np.empty(len(removable), np.int64)
    for j in range(len(bptr) - 1):
        lo, hi = bptr[j], bptr[j + 1]
        order[lo:hi] = lo + np.argsort(-removable[lo:hi], kind="mergesort")
    return order


@numba.njit(cache=True)
def _envelope(bptr, order, removable, psi):
    """(ptr, bins) each class's undominated bins, by falling removable age: those with a
    lower price than every bin of more removable age (the others can beat no row's best
    term for any link: :func:`mfg.sparse_matching.undominated_bins`); a bin with nothing
    removable is none."""
    out = np.empty(len(order), np.int64)
    ptr = np.zeros(len(bptr), np.int64)
    n = 0
    for j in range(len(bptr) - 1):
        lowest = np.inf
        for t in range(bptr[j], bptr[j + 1]):
            b = order[t]
            if removable[b] <= 0.0:
                break
            if psi[b] < lowest:
                out[n] = b
                n += 1
                lowest = psi[b]
        ptr[j + 1] = n
    return ptr, out[:n]


@numba.njit(cache=True)
def _violated(ptr, cls, p, bptr, eptr, ebin, removable, top, psi, phi, tol, most, row_tile,
              class_tile):
    """Arcs (row, bin) of the program whose reduced weight p removable - psi - phi exceeds
    ``tol``, from at most ``most`` classes per row (its most violated: a row priced too low
    would bring in every class it reaches at once; the next round prices it again), and only
    to classes of the row's tile (``row_tile``, ``class_tile``; all zero: the full program).
    A class's largest term is on its undominated bins (``eptr``, ``ebin``), so only a class
    with a violated one is scanned; psi >= 0, so a class whose top removable age cannot beat
    phi + tol has none."""
    n_rows = len(ptr) - 1
    count = 0
    rows = np.empty(0, np.int64)
    bins = np.empty(0, np.int64)
    buf_j = np.empty(16, np.int64)
    buf_k = np.empty(16, np.int64)
    buf_v = np.empty(16)
    for r in range(n_rows):
        n = 0
        for k in range(ptr[r], ptr[r + 1]):
            j = cls[k]
            if p[k] * top[j] - phi[r] <= tol or class_tile[j] != row_tile[r]:
                continue
            best = tol
            for e in range(eptr[j], eptr[j + 1]):
                best = max(best, p[k] * removable[ebin[e]] - psi[ebin[e]] - phi[r])
            if best <= tol:
                continue
            if n == len(buf_j):  # grow the row's buffers
                nj, nk = np.empty(2 * n, np.int64), np.empty(2 * n, np.int64)
                nv = np.empty(2 * n)
                nj[:n], nk[:n], nv[:n] = buf_j[:n], buf_k[:n], buf_v[:n]
                buf_j, buf_k, buf_v = nj, nk, nv
            buf_j[n], buf_k[n], buf_v[n] = j, k, best
            n += 1
        keep = np.sort(np.argsort(-buf_v[:n], kind="mergesort")[:most])
        for t in keep:
            j, k = buf_j[t], buf_k[t]
            for b in range(bptr[j], bptr[j + 1]):
                if p[k] * removable[b] - psi[b] - phi[r] > tol:
                    if count == len(rows):
                        size = 2 * count + 1024
                        nr, nb = np.empty(size, np.int64), np.empty(size, np.int64)
                        nr[:count], nb[:count] = rows[:count], bins[:count]
                        rows, bins = nr, nb
                    rows[count], bins[count] = r, b
                    count += 1
    return rows[:count], bins[:count]


@numba.njit(cache=True)
def _arc_links(ptr, cls, p, bin_class, rows, bins):
    """p of each arc (row, bin): its row's link to the bin's class (rows' classes sorted)."""
    out = np.empty(len(rows))
    for i in range(len(rows)):
        r, j = rows[i], bin_class[bins[i]]
        lo, hi = ptr[r], ptr[r + 1]
        while lo < hi:  # binary search of class j in row r
            mid = (lo + hi) // 2
            if cls[mid] < j:
                lo = mid + 1
            else:
                hi = mid
        out[i] = p[lo]
    return out


@numba.njit(cache=True)
def _row_potentials(rows, w, psi_arc, n_rows):
    """phi_r = max(0, max over row r's arcs of w - psi): the c-transform of the prices."""
    phi = np.zeros(n_rows)
    for i in range(len(rows)):
        v = w[i] - psi_arc[i]
        if v > phi[rows[i]]:
            phi[rows[i]] = v
    return phi


@numba.njit(cache=True)
def _least_prices_arcs(rows, bins, w, basic, slack_row, psi0, tol, rounds):
    """The Bellman-Ford rounds of :func:`mfg.assignment_program._least_prices` over arcs:
    psi_b = max(0, max over arcs y_r + w), y_r = max(0 if row r has slack, max over basic
    arcs psi_b - w), from psi0 (0, or the least prices of fewer constraints: a lower bound of
    these, so the rounds rise to the same least solution) and its y; (settled, psi)."""
    n_rows, n_bins = len(slack_row), len(psi0)
    y = np.full(n_rows, -np.inf)
    for r in range(n_rows):
        if slack_row[r]:
            y[r] = 0.0
    for i in range(len(rows)):
        if basic[i] and psi0[bins[i]] - w[i] > y[rows[i]]:
            y[rows[i]] = psi0[bins[i]] - w[i]
    psi = psi0.copy()
    psi_new = np.zeros(n_bins)
    y_new = np.empty(n_rows)
    for _ in range(rounds):
        psi_new[:] = 0.0
        for i in range(len(rows)):
            if y[rows[i]] == -np.inf:
                continue
            v = y[rows[i]] + w[i]
            if v > psi_new[bins[i]]:
                psi_new[bins[i]] = v
        settled = True
        for b in range(n_bins):
            if psi_new[b] - psi[b] > tol:
                settled = False
        for r in range(n_rows):
            y_new[r] = 0.0 if slack_row[r] else -np.inf
        for i in range(len(rows)):
            if basic[i]:
                v = psi_new[bins[i]] - w[i]
                if v > y_new[rows[i]]:
                    y_new[rows[i]] = v
        for r in range(n_rows):
            if y_new[r] != y[r] and y_new[r] - y[r] > tol:
                settled = False
        if settled:
            return True, psi_new.copy()
        psi[:] = psi_new
        y[:] = y_new
    return False, psi


def _merge(rows: np.ndarray, bins: np.ndarray, more: tuple[np.ndarray, np.ndarray],
           n_bins: int, keep: tuple[np.ndarray, ...] = ()
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray]]:
    """The union of the candidates and ``more``, each arc once, by row then bin; which arcs
    are new (``fresh``), and the candidates' arrays ``keep`` on the union (0 on new arcs)."""
    old = rows * n_bins + bins
    key = np.concatenate([old, more[0] * n_bins + more[1]])
    key.sort()
    key = key[np.concatenate([[True], key[1:] != key[:-1]])]
    at = np.searchsorted(key, old)
    fresh = np.ones(len(key), bool)
    fresh[at] = False
    carried = [np.zeros(len(key)) for _ in keep]
    for x, y in zip(keep, carried, strict=True):
        y[at] = x
    return key // n_bins, key % n_bins, fresh, carried


def _grows(rows: np.ndarray, bins: np.ndarray, more: tuple[np.ndarray, np.ndarray],
           n_bins: int) -> bool:
    """Whether ``more`` holds an arc not among the candidates (a candidate's reduced weight
    above the tolerance would be round-off of the simplex: no new arc, the plan stands)."""
    if not len(more[0]):
        return False
    if not len(rows):
        return True
    key = rows * n_bins + bins  # sorted: _merge keeps the candidates by row then bin
    new = more[0] * n_bins + more[1]
    at = np.minimum(np.searchsorted(key, new), len(key) - 1)
    return bool(np.any(key[at] != new))


def slack_rows(rows: np.ndarray, flow: np.ndarray, supply: np.ndarray, cap: np.ndarray
               ) -> np.ndarray:
    """Which rows the plan leaves short of their supply (their potential is 0). The simplex's
    flows are sums of masses up to the program's total (its dummy row and column carry the
    capacity and the supply), so a row short by less than 1e-12 of that total is round-off:
    a shortfall of 6.5e-11 (of 24,000 in all) made a row slack, and its potential 0 priced
    78,000 unsaturated bins at up to 28 s (a 14 km slot), prices off the optimal face."""
    total = max(float(supply.sum() + cap.sum()), float(supply.max(initial=0.0)),
                float(cap.max(initial=0.0)), 1e-300)
    return np.bincount(rows, flow, minlength=len(supply)) < supply - 1e-12 * total


def sparse_assignment(links: LinkRows, bins: ClassBins, bin_class: np.ndarray,
                      supply: np.ndarray, warm: tuple[np.ndarray, np.ndarray] | None = None,
                      start_capacity: float = START_CAPACITY,
                      row_tile: np.ndarray | None = None) -> SparsePlan:
    """The program's optimal plan and least prices by arc generation (module docstring):
    the first candidates are ``warm``'s arcs and each row's heaviest holding
    ``start_capacity`` times its supply (0: none); with ``row_tile`` (each row's tile) and
    no ``warm``, the support of the tiles' programs (:mod:`mfg.sparse_start`)."""
    top = bins.top()
    n_rows, n_bins = links.rows, bins.size
    order = _by_removable(bins.ptr, bins.removable)
    everywhere = (np.zeros(n_rows, np.int64), np.zeros(len(bins.ptr) - 1, np.int64))

    def violated(psi, phi, tiles=everywhere):
        eptr, ebin = _envelope(bins.ptr, order, bins.removable, psi)
        return _violated(links.ptr, links.cls, links.p, bins.ptr, eptr, ebin, bins.removable,
                         top, psi, phi, REDUCED_WEIGHT_TOL, MOST_ENTERING, *tiles)

    def weights(rows, cols):
        p = _arc_links(links.ptr, links.cls, links.p, bin_class, rows, cols)
        return p, p * bins.removable[cols]

    def extend(rows, cols, more, p, flow):
        """The candidates with the arcs ``more`` added: which are new, the links and weights
        on the union (the new arcs' computed, the others carried), the flow (0 on new arcs)."""
        rows, cols, fresh, (p, flow) = _merge(rows, cols, more, n_bins, (p, flow))
        p[fresh] = weights(rows[fresh], cols[fresh])[0]
        return rows, cols, fresh, p, p * bins.removable[cols], flow

    def generate(rows, cols, tiles=everywhere):
        """The optimum over the arcs within ``tiles`` from the candidates (rows, cols)."""
        p, w = weights(rows, cols)
        known = None
        while True:
            flow, psi = solve_components(rows, cols, w, supply, bins.cap, n_bins, known)
            more = violated(psi, _row_potentials(rows, w, psi[cols], n_rows), tiles)
            if not _grows(rows, cols, more, n_bins):
                return rows, cols, p, w, flow
            rows, cols, fresh, p, w, flow = extend(rows, cols, more, p, flow)
            known = (fresh, flow, psi)

    rows, cols = np.zeros(0, np.int64), np.zeros(0, np.int64)
    if start_capacity > 0 or warm is None:
        tiled = row_tile is not None and warm is None
        tiles = everywhere
        if tiled:
            tile = np.asarray(row_tile, np.int64)
            tiles = (tile, class_tiles(links.ptr, links.cls, links.p, tile, len(bins.ptr) - 1))
        rows, cols = start_arcs(links.ptr, links.cls, links.p, bins.ptr, bins.removable,
                                bins.cap, top, supply, start_capacity, *tiles)
        if tiled:  # the tiles' optimal plan: its support starts the generation
            rows, cols, _, _, flow = generate(rows, cols, tiles)
            rows, cols = rows[flow > 0], cols[flow > 0]
    if warm is not None:
        rows, cols = _merge(rows, cols, warm, n_bins)[:2]
    rows, cols, p, w, flow = generate(rows, cols)
    scale = max(float(supply.max(initial=0.0)), float(bins.cap.max(initial=0.0)), 1e-300)
    slack_row = slack_rows(rows, flow, supply, bins.cap)
    least = np.zeros(n_bins)
    while True:  # the least prices, priced against the full program
        tol = 1e-11 * max(float(np.abs(w).max(initial=0.0)), 1.0)
        settled, least = _least_prices_arcs(rows, cols, w, flow > 1e-12 * scale, slack_row,
                                            least, tol, n_rows + n_bins + 1)
        if not settled:
            raise RuntimeError("minimal prices: the optimality conditions did not settle (a"
                               " positive cycle: the plan is not optimal)")
        more = violated(least, _row_potentials(rows, w, least[cols], n_rows))
        if not _grows(rows, cols, more, n_bins):
            break
        # the plan stands (the simplex's duals priced every arc)
        rows, cols, _, p, w, flow = extend(rows, cols, more, p, flow)
    support = flow > 0.0
    return SparsePlan(rows[support], cols[support], p[support], flow[support], least,
                      (rows, cols))
