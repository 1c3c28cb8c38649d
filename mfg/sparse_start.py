"""The first candidate arcs of a slot's program over the arcs in range
(:mod:`mfg.sparse_program`), and the tiles that keep them apart.

Each row's heaviest arcs, enough to hold ``factor`` times its supply, are the program's first
candidates. On a field many radio ranges wide the rows' heaviest arcs overlap their
neighbours' (a block reaches the classes within 2.7 km, its neighbours nearly the same ones),
so those candidates chain the whole field into one connected program: at 31.6 km 6,400 blocks
and ~1.4 million arcs per slot, and the network simplex's cost grows faster than its size.
Cut into *tiles* (squares of blocks; a class belongs to the tile of the row with its largest
link), a row's first candidates are its arcs to its own tile's classes: the first program is
the tiles' programs side by side. Its plan's support then starts the arc generation over the
full program, whose entering arcs (positive reduced weight) lie near the tiles' borders, so
the candidates stay split into small components, as a warm start's do. The tiles only choose
where the generation starts: it ends at the full program's optimum either way.
"""

from __future__ import annotations

import numba
import numpy as np

ALPHA_STEP = 0.5  # the first candidates' weight threshold falls by this factor until they do
# a tile's side in assignment blocks (395 m each on a large field: ~4 km, a radio range and a
# half); a block grid at most this wide is one tile (the first candidates as before)
TILE_BLOCKS = 10


def block_tiles(blocks: np.ndarray, blocks_per_side: int, tile: int = TILE_BLOCKS
                ) -> np.ndarray | None:
    """The tile of each of ``blocks`` (indices of a ``blocks_per_side`` square grid, row
    major): squares of ``tile`` x ``tile`` blocks; None where the grid is one tile."""
    if blocks_per_side <= tile:
        return None
    per_side = -(-blocks_per_side // tile)
    bx, by = np.divmod(np.asarray(blocks, dtype=np.int64), blocks_per_side)
    return (bx // tile) * per_side + by // tile


@numba.njit(cache=True)
def class_tiles(ptr, cls, p, row_tile, n_classes):
    """Each class's tile: that of the row with its largest link (the first such row; -1
    where no row reaches it)."""
    best = np.zeros(n_classes)
    out = np.full(n_classes, -1, np.int64)
    for r in range(len(ptr) - 1):
        for k in range(ptr[r], ptr[r + 1]):
            if p[k] > best[cls[k]]:
                best[cls[k]] = p[k]
                out[cls[k]] = row_tile[r]
    return out


@numba.njit(cache=True)
def start_arcs(ptr, cls, p, bptr, removable, cap, top, supply, factor, row_tile, class_tile):
    """Per row, the arcs of weight >= alpha x its heaviest, alpha halved until they hold
    ``factor`` x its supply (or every arc of positive weight is in); only arcs to classes of
    the row's own tile (``row_tile``, ``class_tile``; all zero: no tiles)."""
    n_rows = len(ptr) - 1
    alphas = np.ones(n_rows)
    counts = np.zeros(n_rows, dtype=np.int64)
    for r in range(n_rows):
        wmax = 0.0
        for k in range(ptr[r], ptr[r + 1]):
            if class_tile[cls[k]] == row_tile[r]:
                wmax = max(wmax, p[k] * top[cls[k]])
        if wmax <= 0.0:
            continue
        alpha = 0.5
        while True:
            held, n = 0.0, 0
            for k in range(ptr[r], ptr[r + 1]):
                if p[k] * top[cls[k]] < alpha * wmax or class_tile[cls[k]] != row_tile[r]:
                    continue
                for b in range(bptr[cls[k]], bptr[cls[k] + 1]):
                    if p[k] * removable[b] >= alpha * wmax and removable[b] > 0.0:
                        held += cap[b]
                        n += 1
            if held >= factor * supply[r] or alpha < 1e-12:
                break
            alpha *= ALPHA_STEP
        alphas[r], counts[r] = alpha * wmax, n
    total = counts.sum()
    rows, bins = np.empty(total, np.int64), np.empty(total, np.int64)
    i = 0
    for r in range(n_rows):
        if counts[r] == 0:
            continue
        for k in range(ptr[r], ptr[r + 1]):
            if p[k] * top[cls[k]] < alphas[r] or class_tile[cls[k]] != row_tile[r]:
                continue
            for b in range(bptr[cls[k]], bptr[cls[k] + 1]):
                if p[k] * removable[b] >= alphas[r] and removable[b] > 0.0:
                    rows[i], bins[i] = r, b
                    i += 1
    return rows, bins
