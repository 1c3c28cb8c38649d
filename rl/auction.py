"""Bertsekas' forward auction for the one-slot assignment on padded candidate lists, compiled.

Persons are UAVs, objects sensors; UAV i values sensor ``cand[i, k]`` at ``score[i, k]`` (pairs
with cand < 0 or score <= 0 are not links) and may also stay unassigned, at value 0 (a private
dummy object nobody else wants). Every unassigned UAV in turn bids for its best object j1 at the
current prices psi: it raises psi_j1 by v1 - v2 + eps (v1, v2 its best and second-best net values
w - psi, the dummy's 0 among them) and takes j1 from its holder, who bids again later.

Optimality: every bid leaves its bidder within eps of its best net value (eps-complementary
slackness), and a sensor nobody ever bid on keeps price 0, the least price, which is what the
asymmetric problem (fewer UAVs than sensors) needs; so the final assignment's total score is
within n eps of the optimum on those pairs (Bertsekas, "Network Optimization", 1998, §7.2).
:func:`auction` takes eps = gap * max score / n, so the total is within ``gap`` max score of
the optimum, and reports the dual bound, which certifies the gap a posteriori.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def _auction(cand: np.ndarray, score: np.ndarray, num_sensors: int, eps: float
             ) -> tuple[np.ndarray, np.ndarray, int]:
    n, k = cand.shape
    # each UAV's candidates by score, best first: prices are >= 0, so a bid's scan stops at
    # the first score no better than the second-best net value found so far (exact)
    order = np.empty((n, k), np.int64)
    for i in range(n):
        order[i] = np.argsort(-score[i])
    price = np.zeros(num_sensors)
    owner = np.full(num_sensors, -1, np.int64)
    sensor = np.full(n, -1, np.int64)
    queue = np.arange(n)  # a ring of the UAVs still to bid (each at most once in it)
    head, size, bids = 0, n, 0
    while size > 0:
        i = queue[head]
        head = (head + 1) % n
        size -= 1
        best, second, best_j = 0.0, 0.0, -1  # the dummy: value 0, never taken by another
        for c in range(k):
            w = score[i, order[i, c]]
            if w <= second:
                break
            j = cand[i, order[i, c]]
            if j < 0:
                continue
            v = w - price[j]
            if v > best:
                second, best, best_j = best, v, j
            elif v > second:
                second = v
        bids += 1
        if best_j < 0:  # nothing is worth more than staying unassigned
            continue
        price[best_j] += best - second + eps
        previous = owner[best_j]
        owner[best_j], sensor[i] = i, best_j
        if previous >= 0:
            sensor[previous] = -1
            queue[(head + size) % n] = previous
            size += 1
    return sensor, price, bids


def auction(cand: np.ndarray, score: np.ndarray, num_sensors: int, gap: float = 1e-6
            ) -> tuple[np.ndarray, float, int]:
    """(sensor (I,), certified gap, bids): distinct sensors (-1: unassigned) whose total score
    is within ``gap`` max score of the optimum over the pairs (module doc); the certified gap
    is the dual bound less the total found, relative to the max score (<= gap)."""
    cand = np.ascontiguousarray(cand, dtype=np.int64)
    score = np.ascontiguousarray(score, dtype=np.float64)
    n = cand.shape[0]
    ok = (cand >= 0) & (score > 0)
    if n == 0 or not ok.any():
        return np.full(n, -1, dtype=np.int64), 0.0, 0
    top = float(score[ok].max())
    eps = gap * top / n
    sensor, price, bids = _auction(cand, score, num_sensors, eps)
    got = sensor >= 0
    total = float(np.take_along_axis(score, np.argmax(cand == sensor[:, None], axis=1)[:, None],
                                     axis=1)[got, 0].sum())
    # dual: u_i = max(0, max_j w_ij - psi_j) and psi are feasible, so OPT <= sum u + sum psi
    net = np.where(ok, score - price[np.where(cand >= 0, cand, 0)], 0.0)
    dual = float(np.maximum(net.max(axis=1), 0.0).sum() + price.sum())
    return sensor, max(dual - total, 0.0) / top, bids
