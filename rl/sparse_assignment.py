"""The one-slot max-weight assignment on sparse neighbour lists (:mod:`rl.neighbours`).

Each UAV's candidates are the sensors within its link radius (p_link >= tol), each with a score
computed elementwise from (link, age): the matching heuristic's p_ij (A_j - S_j) by default
(:func:`linear_score`), any other weight of the same two arrays slots in. The assignment of UAVs
to distinct sensors maximising the total score on those pairs is Bertsekas' auction
(:func:`rl.auction.auction`), within ``gap`` (default 1e-6) times the largest score of the
optimum on them, the gap certified by its dual each slot.

The gap to the dense assignment on all I x J pairs (:func:`rl.heuristics.matching_schedule`)
is then the tolerance's: the dense optimum restricted to the admitted pairs is feasible here and
loses less than tol w_max per UAV (each dropped pair succeeds with probability < tol), so per slot
W_sparse >= W_dense - I (tol + gap / I) max_j w_j; with tol = 0 every pair is admitted and the two
choose alike (tests/test_sparse_assignment.py checks both).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mfg.system.channel import make_link_probability
from rl.indices import pair_score
from rl.neighbours import SKIN_FRACTION, NeighbourLists, Neighbours, link_radius

DEFAULT_GAP = 1e-6  # the auction's total within this many max scores of the optimum

Score = Callable[[np.ndarray, np.ndarray], np.ndarray]


def linear_score(link: np.ndarray, age: np.ndarray) -> np.ndarray:
    """p_ij (A_j - S_j): the matching heuristic's weight, the expected age a poll removes."""
    return link * age


def sparse_matching_schedule(candidates: np.ndarray, link: np.ndarray, weight: np.ndarray,
                             score: Score = linear_score, gap: float = DEFAULT_GAP
                             ) -> np.ndarray:
    """(B, I) sensors by the max-weight assignment on the neighbour lists: ``candidates``
    (B, I, K) (-1: none), their links ``link`` (B, I, K) (0: beyond the radius), the ages
    ``weight`` (B, J) (A_j - S_j). Like :func:`rl.heuristics.matching_schedule`, a UAV left
    without a sensor (all of its candidates went to others, or I > J) is matched in a further
    round on what the earlier polls leave, the scores times 1 - p of the UAV already on j; -1
    marks a UAV with no candidate at all."""
    from rl.auction import auction  # compiled (numba): loaded when a sparse slot first runs

    if not np.all(np.isfinite(weight)):
        raise ValueError("matching: the ages must be finite numbers")
    b, n, _ = candidates.shape
    j = weight.shape[1]
    safe = np.where(candidates >= 0, candidates, 0)
    sensor = np.full((b, n), -1, dtype=np.int64)
    for e in range(b):
        left, keep = np.arange(n), np.ones(j)  # keep: the chance j is still unrefreshed
        while left.size:
            cand, p = candidates[e, left], link[e, left]
            pairs = safe[e, left]
            s = np.where(p > 0, score(p, weight[e][pairs]) * keep[pairs], 0.0)
            got_sensor, _, _ = auction(cand, s, j, gap)
            got = got_sensor >= 0
            if not got.any():
                break
            sensor[e, left[got]] = got_sensor[got]
            p_got = np.take_along_axis(p[got], np.argmax(cand[got] == got_sensor[got, None],
                                                         axis=1)[:, None], axis=1)[:, 0]
            keep[got_sensor[got]] *= 1.0 - p_got
            left = left[~got]
    return sensor


STRIP_FRACTION = 0.5  # the spatial order's strips are this fraction of the link radius high


def spatial_order(points: np.ndarray, strip: float) -> np.ndarray:
    """The indices of ``points`` (N, 2) along a boustrophedon: strips ``strip`` m high, bottom
    to top, each swept left to right then right to left. Points near in the plane are then
    near in the order, which is what keeps the auction's prices and the gathers of a UAV's
    neighbours in cache on a large field (the sensors a run of UAVs reaches lie in a few
    short stretches of the order)."""
    row = np.floor(points[:, 1] / strip) if np.isfinite(strip) else np.zeros(len(points))
    sweep = np.where(row % 2 == 0, points[:, 0], -points[:, 0])
    return np.lexsort((sweep, row))


class SparseMatcher:
    """The matching heuristic's assignment on the swarm's neighbour lists: links within the
    radius where p_link >= ``tolerance``, the rest never looked at (:mod:`rl.neighbours`). A
    UAV with no sensor in reach polls its nearest one (it removes < tol of its age).

    The lists hold the sensors by their rank in :func:`spatial_order` (``order[rank]`` is the
    sensor), and each slot the auction takes the UAVs in that order too: the same assignment
    as in index order, up to the auction's ties, with a UAV's cost per slot flat in J (on
    index order the prices of a large field's sensors fall out of cache:
    docs/performance.md, section (h))."""

    def __init__(self, core, tolerance: float, score: Score = linear_score,
                 gap: float = DEFAULT_GAP) -> None:
        self.tolerance, self.score, self.gap = tolerance, score, gap
        self.radius = link_radius(core.p_link, tolerance)
        self.strip = STRIP_FRACTION * self.radius
        self.order = spatial_order(core.sensors, self.strip)  # rank -> sensor
        self.lists = NeighbourLists(core.sensors[self.order], self.radius)

    def schedule(self, core) -> np.ndarray:
        """(B, I) this slot's sensors for ``core``'s swarm."""
        pos = core.state.pos
        near = self.lists.update(pos)
        rows = np.stack([spatial_order(p, self.strip) for p in pos])[..., None]  # (B, I, 1)
        along = Neighbours(np.take_along_axis(near.index, rows, axis=1),
                           np.take_along_axis(near.dist, rows, axis=1))
        rank = sparse_matching_schedule(along.index, along.link(core.p_link),
                                        core.residual_age()[:, self.order], self.score,
                                        self.gap)
        lost = rank < 0
        if lost.any():  # rows[..., 0][lost]: the UAVs of those rows
            rank[lost] = self.lists.tree.query(np.take_along_axis(pos, rows, axis=1)[lost])[1]
        sensor = np.empty_like(rank)
        np.put_along_axis(sensor, rows[..., 0], self.order[rank], axis=1)
        return sensor


def sparse_matcher(core, weight: str, tolerance: float, sparse_pairs: int
                   ) -> SparseMatcher | None:
    """The assignment of ``core``'s swarm on neighbour lists, scored by the weight named
    ``weight`` (:func:`rl.indices.pair_score`), where the swarm has more than ``sparse_pairs``
    UAV-sensor pairs; None below, where the dense Hungarian path runs. The matching heuristic
    and the MFG controller's matching rule both take their path from here."""
    if not use_sparse(core.num_uavs, core.num_sensors, sparse_pairs):
        return None
    return SparseMatcher(core, tolerance, pair_score(weight, core))


def use_sparse(num_uavs: int, num_sensors: int, sparse_pairs: int) -> bool:
    """Whether a swarm takes the sparse path: more than ``sparse_pairs`` UAV-sensor pairs
    (0: always; the dense path below, whose numbers the small swarms keep)."""
    return num_uavs * num_sensors > sparse_pairs


def sparse_pairs_per_uav(scenario, tolerance: float) -> int:
    """About how many candidates a UAV's padded row holds on ``scenario``'s field: the sensors
    of a uniform layout within R + skin, twice that for the longest row and clustering (the
    memory check's estimate; at most J)."""
    radius = link_radius(make_link_probability(scenario), tolerance) * (1.0 + SKIN_FRACTION)
    share = min(1.0, np.pi * radius * radius / scenario.area**2)
    return int(min(scenario.num_sensors, 2.0 * share * scenario.num_sensors + 64))


def pairs_per_uav(scenario, tolerance: float, sparse_pairs: int) -> int:
    """The UAV-sensor pairs per UAV that a slot of the assignment works on (the memory
    check's): every sensor on the dense path, :func:`sparse_pairs_per_uav` on the sparse."""
    if not use_sparse(scenario.num_uavs, scenario.num_sensors, sparse_pairs):
        return scenario.num_sensors
    return sparse_pairs_per_uav(scenario, tolerance)


def assignment_summary(policy, scenario) -> dict:
    """What ``summary.json`` says of a matching policy's assignment path: ``dense`` (Hungarian
    on every pair) or ``sparse`` with its tolerance and link radius; {} for other policies."""
    pairs = getattr(policy, "sparse_pairs", None)
    if pairs is None:
        return {}
    if not use_sparse(scenario.num_uavs, scenario.num_sensors, pairs):
        return {"assignment": "dense"}
    return {"assignment": "sparse", "link_tolerance": policy.link_tolerance,
            "link_radius_m": link_radius(make_link_probability(scenario),
                                         policy.link_tolerance)}
