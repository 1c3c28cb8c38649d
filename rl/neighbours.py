"""Sparse UAV-sensor neighbour lists: only the links that can succeed.

A poll of a sensor farther than the **link radius** R succeeds with probability below the
**link tolerance** tol (p_link falls with distance), so every per-slot computation over UAV-sensor
pairs — the assignment's weights, the learners' per-sensor features — can skip those pairs:
what a UAV forgoes by never polling beyond R is at most tol success probability per slot.

The lists are Verlet lists (as in molecular dynamics): each UAV's sensors within R + skin are
found with a k-d tree (:class:`scipy.spatial.cKDTree`) over the sensors, built once, and kept
while no UAV has moved more than ``skin`` since; every slot only the cached pairs' distances are
computed and those beyond R masked out. A UAV that moved less than the skin cannot have a sensor
within R that is not in its cached list, so the lists are exact at every slot; hovering swarms
rebuild them about once an episode.

Layout: per episode and UAV a padded row of K candidate sensors, ``index`` (B, I, K) (-1 pads
a short row) and ``dist`` (B, I, K) (inf on pads and on cached sensors beyond R), K the longest
row. With tol = 0 every link counts (R = inf) and every row holds all J sensors, in index
order: the dense case, which the tests compare against.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

LINK_TOLERANCE = 0.01  # default: links below 1% success are not looked at
SKIN_FRACTION = 0.1  # the Verlet skin as a fraction of R: 21% more cached pairs, rare rebuilds
RADIUS_SEARCH_MAX = 2e6  # m: beyond any field's diagonal (L <= 1e6 m)


def link_radius(p_link: Callable[[np.ndarray], np.ndarray], tolerance: float) -> float:
    """The largest distance R with p_link(R) >= ``tolerance`` (m; inf when tol <= 0 or p_link
    never falls below it). p_link must be non-increasing in distance, which is checked on a
    fine grid (the air-to-ground channel is: more path loss and less line of sight with
    distance); R comes from bisection to 1e-9 relative."""
    if tolerance <= 0.0:
        return float("inf")
    grid = np.concatenate([[0.0], np.geomspace(1e-3, RADIUS_SEARCH_MAX, 20001)])
    with np.errstate(under="ignore"):  # far links underflow to 0, as they should
        p = p_link(grid)
    if np.any(np.diff(p) > 1e-12):
        raise ValueError("link_tolerance needs p_link non-increasing in distance; this"
                         " channel's is not: set heuristics.link_tolerance = 0")
    if p[-1] >= tolerance:
        return float("inf")
    if p[0] < tolerance:
        return 0.0
    k = int(np.argmax(p < tolerance))  # first grid point below the tolerance
    lo, hi = float(grid[k - 1]), float(grid[k])
    while hi - lo > 1e-9 * hi:
        mid = 0.5 * (lo + hi)
        if p_link(np.array(mid)) >= tolerance:
            lo = mid
        else:
            hi = mid
    return lo


@dataclass
class Neighbours:
    """One slot's candidate sensors per episode and UAV (module doc for the layout)."""

    index: np.ndarray  # (B, I, K) int64 sensor indices, -1 on pads
    dist: np.ndarray  # (B, I, K) distances, m; inf on pads and beyond the link radius

    @property
    def valid(self) -> np.ndarray:
        """(B, I, K) the pairs within the link radius."""
        return np.isfinite(self.dist)

    def link(self, p_link: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        """(B, I, K) p_link on the valid pairs, 0 elsewhere (p_link evaluated only there)."""
        out = np.zeros(self.dist.shape)
        ok = self.valid
        out[ok] = p_link(self.dist[ok])
        return out


class NeighbourLists:
    """Verlet neighbour lists of UAVs over fixed sensors (module doc): :meth:`update` gives the
    slot's :class:`Neighbours` from the UAV positions."""

    def __init__(self, sensors: np.ndarray, radius: float,
                 skin: float | None = None) -> None:
        self.sensors = np.asarray(sensors, dtype=float)
        self.radius = float(radius)
        self.skin = SKIN_FRACTION * radius if skin is None else float(skin)
        self.tree = cKDTree(self.sensors)
        self._anchor: np.ndarray | None = None  # positions the cached lists were built at
        self._index: np.ndarray | None = None
        self.rebuilds = 0  # how often the lists were built (for the benchmarks)

    @property
    def dense(self) -> bool:
        """Whether every link counts (R = inf): every row is all J sensors."""
        return not np.isfinite(self.radius)

    def update(self, pos: np.ndarray) -> Neighbours:
        """The candidates within R of each UAV at ``pos`` (B, I, 2)."""
        pos = np.asarray(pos, dtype=float)
        if self.dense:
            j = len(self.sensors)
            index = np.broadcast_to(np.arange(j), (*pos.shape[:2], j))
        else:
            if self._stale(pos):
                self._rebuild(pos)
            index = self._index
        safe = np.where(index >= 0, index, 0)
        diff = pos[:, :, None, :] - self.sensors[safe]
        dist = np.sqrt(np.einsum("bikx,bikx->bik", diff, diff))
        dist[(index < 0) | (dist > self.radius)] = np.inf
        return Neighbours(index=np.asarray(index), dist=dist)

    def _stale(self, pos: np.ndarray) -> bool:
        if self._anchor is None or self._anchor.shape != pos.shape:
            return True
        moved = np.einsum("bix,bix->bi", pos - self._anchor, pos - self._anchor)
        return bool(moved.max() > self.skin * self.skin)

    def _rebuild(self, pos: np.ndarray) -> None:
        """Each UAV's sensors within R + skin, by one k-d tree query per episode, padded."""
        reach = self.radius + self.skin
        rows = []
        for b in range(pos.shape[0]):
            found = cKDTree(pos[b]).sparse_distance_matrix(self.tree, reach,
                                                           output_type="ndarray")
            order = np.lexsort((found["j"], found["i"]))  # by UAV, then sensor index
            rows.append((found["i"][order], found["j"][order]))
        n = pos.shape[1]
        width = max([1] + [int(np.bincount(i, minlength=n).max()) for i, _ in rows if len(i)])
        index = np.full((pos.shape[0], n, width), -1, dtype=np.int64)
        for b, (i, j) in enumerate(rows):
            start = np.searchsorted(i, np.arange(n))
            index[b, i, np.arange(len(i)) - start[i]] = j
        self._index, self._anchor = index, pos.copy()
        self.rebuilds += 1
