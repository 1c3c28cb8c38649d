"""The class form's links stored per cell in range, and its slot program over them
(docs/performance.md, "(i)").

A class reaches the cells within the distance where p_link falls below 1e-12 of its top
(2.7 km at the paper's channel: :func:`mfg.sensor_classes.class_links`), so the links from the
PDE's cells to the classes are a sparse (N, M) matrix: at 31.6 km (239 x 239 cells and as
many classes) its dense form needs ~98 GiB, its entries in range ~1 GB. What the matching
model needs from it:

- each assignment block's link to the classes, its cells' supply-weighted mean, on the
  fixed pattern of (block, class) pairs in range (:class:`SparseLinks`: one weighted sum per
  entry per slot);
- the slot's program over those links (:func:`mfg.sparse_program.sparse_assignment`), or
  the dense program of :mod:`mfg.assignment_program` where it is small (its rows times its
  columns at most :data:`DENSE_PROGRAM_ENTRIES`);
- the gain phi(x) = max(0, max_{j, r} (P_xj removable_jr - psi_jr)) on the cells, scanning each
  cell's classes by falling link (:func:`c_transform_sparse`), the same maximum as
  :func:`mfg.matching.c_transform`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import scipy.sparse as sp

from mfg.sparse_program import ClassBins, LinkRows, sparse_assignment

# the dense program where its (rows x columns) is at most this (small fields and the tests);
# beyond, the sparse one: at I = 300, J = 3,000 on 1 km (64 blocks x ~25,000 live bins) a
# Nash iteration took 1.6-2.3 s on it against 3.8-4.7 s on the dense one (load 6), at 5 km
# (169 blocks) 2.8 against 27.7 s (docs/performance.md, "(i)")
DENSE_PROGRAM_ENTRIES = 200_000


@numba.njit(cache=True)
def undominated_bins(removable: np.ndarray, psi: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(slopes (J, C), prices (J, C), counts (J,)): each sensor's bins that can be the best
    term p removable - psi for some link p in [0, 1], by falling removable age. A bin with no
    more removable age and no lower price than another is dominated for every p, and a bin
    with nothing removable is below the floor 0: dropped (most bins are empty or dominated:
    with 16 classes and a bin per slot the full scan took 7.3 of the 9 s of an n = 64 solve)."""
    n_sensors, n_bins = removable.shape
    slopes = np.zeros((n_sensors, n_bins))
    prices = np.zeros((n_sensors, n_bins))
    counts = np.zeros(n_sensors, dtype=np.int64)
    for j in range(n_sensors):
        lowest = np.inf
        for r in np.argsort(-removable[j]):
            if removable[j, r] <= 0.0:
                break
            if psi[j, r] < lowest:
                slopes[j, counts[j]] = removable[j, r]
                prices[j, counts[j]] = psi[j, r]
                counts[j] += 1
                lowest = psi[j, r]
    return slopes, prices, counts


@numba.njit(cache=True)
def best_bin_term(p: float, slopes: np.ndarray, prices: np.ndarray, count: int,
                  best: float) -> float:
    """max(best, max_r p slopes_r - prices_r) over a sensor's first ``count`` (undominated)
    bins: one sensor's terms in a cell's scan, dense (:func:`mfg.matching.c_transform`) and
    sparse (:func:`_c_transform_sparse`) alike."""
    for r in range(count):
        v = p * slopes[r] - prices[r]
        if v > best:
            best = v
    return best


@numba.njit(cache=True)
def _sort_rows_by_value(ptr, idx, val):
    """Each CSR row's entries by falling value (ties by column)."""
    out_idx, out_val = np.empty_like(idx), np.empty_like(val)
    for r in range(len(ptr) - 1):
        lo, hi = ptr[r], ptr[r + 1]
        order = np.argsort(-val[lo:hi], kind="mergesort")
        out_idx[lo:hi] = idx[lo:hi][order]
        out_val[lo:hi] = val[lo:hi][order]
    return out_idx, out_val


@numba.njit(cache=True)
def _c_transform_sparse(ptr, idx, val, removable, psi):
    """:func:`mfg.matching.c_transform` on CSR links whose rows run by falling link: a cell's
    scan stops at the first class whose link times the largest removable age cannot beat the
    best term so far (a class it does not reach has link 0 and no term above 0)."""
    slopes, prices, counts = undominated_bins(removable, psi)
    top = slopes[:, 0]
    top_all = top.max()
    n_cells = len(ptr) - 1
    phi = np.zeros(n_cells)
    for i in range(n_cells):
        best = 0.0
        for k in range(ptr[i], ptr[i + 1]):
            j, p = idx[k], val[k]
            if p * top_all <= best:
                break
            if p * top[j] <= best:
                continue
            best = best_bin_term(p, slopes[j], prices[j], counts[j], best)
        phi[i] = best
    return phi


@numba.njit(cache=True)
def _block_sums(ptr, val, entry, weight, n_entries):
    """sum over each (block, class) entry of its cells' links times their weights."""
    out = np.zeros(n_entries)
    for cell in range(len(ptr) - 1):
        w = weight[cell]
        for k in range(ptr[cell], ptr[cell + 1]):
            out[entry[k]] += val[k] * w
    return out


@numba.njit(cache=True)
def _block_pattern(ptr, idx, cells, starts, n_classes):
    """(entry (nnz,) of each link, entry block, entry class): the (block, class) pairs in
    range, by block then class, one pass over each block's cells (a class marker per block
    in place of a sort of every link)."""
    entry = np.empty(len(idx), np.int32)
    mark = np.full(n_classes, -1, np.int64)
    n_blocks = len(starts) - 1
    counts = np.zeros(n_blocks, np.int64)
    for b in range(n_blocks):  # the classes of each block
        for c in cells[starts[b]:starts[b + 1]]:
            for k in range(ptr[c], ptr[c + 1]):
                if mark[idx[k]] != b:
                    mark[idx[k]] = b
                    counts[b] += 1
    entry_block = np.empty(counts.sum(), np.int64)
    entry_cls = np.empty(counts.sum(), np.int64)
    mark[:] = -1
    pos = np.empty(n_classes, np.int64)
    at = 0
    for b in range(n_blocks):
        first = at
        for c in cells[starts[b]:starts[b + 1]]:
            for k in range(ptr[c], ptr[c + 1]):
                if mark[idx[k]] != b:
                    mark[idx[k]] = b
                    entry_cls[at] = idx[k]
                    at += 1
        entry_cls[first:at] = np.sort(entry_cls[first:at])
        entry_block[first:at] = b
        for e in range(first, at):
            pos[entry_cls[e]] = e
        for c in cells[starts[b]:starts[b + 1]]:
            for k in range(ptr[c], ptr[c + 1]):
                entry[k] = pos[idx[k]]
    return entry, entry_block, entry_cls


@dataclass(frozen=True)
class SparseLinks:
    """The (N, M) links of the PDE's cells to the classes in range: CSR ``ptr`` (N + 1),
    each cell's classes ``cls`` by falling link ``p`` (the gains' scan order); every cell's
    assignment block ``block_of_cell`` of ``n_blocks``; and the (block, class) pairs in range
    (``entry_block``, ``entry_cls``, sorted by block then class), ``entry`` (nnz,) each
    link's pair. Built by :meth:`build` from a CSR matrix."""

    ptr: np.ndarray
    cls: np.ndarray
    p: np.ndarray
    n_classes: int
    block_of_cell: np.ndarray
    n_blocks: int
    entry: np.ndarray
    entry_block: np.ndarray
    entry_cls: np.ndarray

    @classmethod
    def build(cls, matrix: sp.csr_matrix, block_of_cell: np.ndarray, n_blocks: int
              ) -> SparseLinks:
        ptr = matrix.indptr.astype(np.int64)
        idx, val = _sort_rows_by_value(ptr, matrix.indices.astype(np.int32), matrix.data)
        n_classes = matrix.shape[1]
        block_of_cell = np.asarray(block_of_cell, dtype=np.int64)
        cells = np.argsort(block_of_cell, kind="stable")
        starts = np.searchsorted(block_of_cell[cells], np.arange(n_blocks + 1))
        entry, entry_block, entry_cls = _block_pattern(ptr, idx, cells, starts, n_classes)
        return cls(ptr, idx, val, n_classes, block_of_cell, n_blocks, entry, entry_block,
                   entry_cls)

    @property
    def shape(self) -> tuple[int, int]:
        return (len(self.ptr) - 1, self.n_classes)

    @property
    def nnz(self) -> int:
        return len(self.p)

    def gains(self, removable: np.ndarray, psi: np.ndarray) -> np.ndarray:
        """(N,) phi on the cells (module docstring)."""
        return _c_transform_sparse(self.ptr, self.cls, self.p, removable, psi)

    def block_links(self, cell_supply: np.ndarray) -> tuple[np.ndarray, LinkRows]:
        """(supply (blocks,), the busy blocks' links): each block's polling mass, and its
        link to every class in range, its cells' supply-weighted mean (the plain mean where
        it is empty), as rows of the busy blocks (supply > 0) in block order."""
        block, nb = self.entry_block, self.n_blocks
        supply = np.bincount(self.block_of_cell, cell_supply, minlength=nb)
        weight = np.where(supply[self.block_of_cell] > 0, cell_supply, 1.0)
        total = np.bincount(self.block_of_cell, weight, minlength=nb)
        link = _block_sums(self.ptr, self.p, self.entry, weight, len(block))
        link /= total[block]
        busy = supply > 0
        keep = busy[block]
        counts = np.bincount(block[keep], minlength=nb)[busy]
        ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        return supply, LinkRows(ptr, self.entry_cls[keep], link[keep])


def dense_rows(links: LinkRows, n_classes: int) -> np.ndarray:
    """(rows, M) the links as a dense matrix (0 out of range)."""
    out = np.zeros((links.rows, n_classes))
    out[np.repeat(np.arange(links.rows), np.diff(links.ptr)), links.cls] = links.p
    return out


def sparse_slot(links: LinkRows, bin_class: np.ndarray, removable: np.ndarray,
                cap: np.ndarray, supply: np.ndarray, n_classes: int,
                warm: tuple[np.ndarray, np.ndarray] | None, start_capacity: float,
                row_tile: np.ndarray | None = None):
    """(polls received per bin x link, summed over rows (L,), prices (L,), the arcs to warm
    the next solve with) of the slot's program on the live bins (sorted by class); a cold
    start (no ``warm``) within each row's tile ``row_tile`` (:mod:`mfg.sparse_start`)."""
    ptr = np.searchsorted(bin_class, np.arange(n_classes + 1)).astype(np.int64)
    plan = sparse_assignment(links, ClassBins(ptr, removable, cap), bin_class, supply, warm,
                             start_capacity, row_tile)
    refreshed = np.bincount(plan.bin, plan.flow * plan.p, minlength=len(cap))
    return refreshed, plan.psi, (plan.row, plan.bin)
