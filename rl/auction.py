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

A forward auction with a small eps can fight a long price war: where every UAV reaches every
sensor and many sensors are alike (a dense field), each bid raises a price by little more than
eps, and one slot took millions of bids (measured: I = 300, J = 1,500 on 1 km, 2.6-7.9 million
bids and 1.1-3.4 s a slot). So the auction stops after ``BIDS_PER_UAV`` bids per UAV and the
slot is solved exactly instead, by scipy's sparse Jonker-Volgenant (LAPJVsp,
:func:`exact_assignment`; 0.14-0.18 s on those slots, the same sensors). Where the auction
ends within its budget (every swarm of the paper's density measured: at most 74 bids per UAV
at I = 1,000, J = 5,000 on 7,071 m) nothing changes. With more UAVs than sensors in reach the
bidders can only fight over them, so such a slot goes to the exact solver at once, the sensors
as the side matched in full (I = 3,000, J = 100 on 1 km: two episodes of `train-rl --algo
matching` took 127.6 s of evaluation before, 20.3 s now).

Both see only each UAV's n best candidates (n UAVs; :func:`best_candidates`): some optimal
assignment uses no other pair, since a UAV on a sensor outside its n best always finds one of
them free (the other n - 1 UAVs hold at most n - 1) and scores no less there. On a dense
field this cuts a UAV's row from J to I pairs; where a row holds at most n pairs (every swarm
of the paper's density) nothing is cut.
"""

from __future__ import annotations

import numba
import numpy as np

BIDS_PER_UAV = 200  # the auction's budget (module doc); past it the slot is solved exactly


@numba.njit(cache=True)
def _auction(cand: np.ndarray, score: np.ndarray, num_sensors: int, eps: float,
             max_bids: int) -> tuple[np.ndarray, np.ndarray, int, bool]:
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
        if bids >= max_bids:  # a price war: the caller solves the slot exactly
            return sensor, price, bids, False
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
    return sensor, price, bids, True


def exact_assignment(cand: np.ndarray, score: np.ndarray, num_sensors: int) -> np.ndarray:
    """The optimum of the auction's problem (module doc), by scipy's sparse Jonker-Volgenant
    on the sensors that are some UAV's link. The smaller side is the one matched in full (the
    solver's cost grows with it: with more UAVs than sensors, every sensor is matched): each
    of its members gets a dummy partner of value 0, so a full matching exists, and the weights
    are shifted by a constant, as the solver wants non-zero ones and every full matching has
    as many edges."""
    from scipy.sparse import csr_array
    from scipy.sparse.csgraph import min_weight_full_bipartite_matching

    n, k = cand.shape
    ok = ((cand >= 0) & (score > 0)).ravel()
    uav = np.repeat(np.arange(n), k)[ok]
    used, col = np.unique(cand.ravel()[ok], return_inverse=True)  # the linked sensors
    w = score.ravel()[ok]
    shift = 1.0 + float(w.max())
    rows, cols, size = (uav, col, (n, used.size)) if n <= used.size else \
        (col, uav, (used.size, n))
    full = size[0]  # the side matched in full, each with its own dummy partner
    graph = csr_array((np.concatenate([w + shift, np.full(full, shift)]),
                       (np.concatenate([rows, np.arange(full)]),
                        np.concatenate([cols, size[1] + np.arange(full)]))),
                      shape=(full, size[1] + full))
    r, c = min_weight_full_bipartite_matching(graph, maximize=True)
    real = c < size[1]
    sensor = np.full(n, -1, dtype=np.int64)
    if n <= used.size:
        sensor[r[real]] = used[c[real]]
    else:
        sensor[c[real]] = used[r[real]]
    return sensor


def best_candidates(cand: np.ndarray, score: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each row's ``n`` best-scored pairs (n: the rows; module doc), all where a row has no
    more."""
    n, k = cand.shape
    if k <= n:
        return cand, score
    keep = np.argpartition(np.where(cand >= 0, -score, np.inf), n - 1, axis=1)[:, :n]
    return np.take_along_axis(cand, keep, axis=1), np.take_along_axis(score, keep, axis=1)


def linked_sensors(linked: np.ndarray, num_sensors: int) -> int:
    """How many distinct sensors the flat array ``linked`` names: by a mask, not a sort (it
    runs every slot; np.unique took 0.37 s on the 2.8 million pairs of I = 5,000)."""
    seen = np.zeros(num_sensors, dtype=bool)
    seen[linked] = True
    return int(np.count_nonzero(seen))


def auction(cand: np.ndarray, score: np.ndarray, num_sensors: int, gap: float = 1e-6
            ) -> tuple[np.ndarray, float, int]:
    """(sensor (I,), certified gap, bids): distinct sensors (-1: unassigned) whose total score
    is within ``gap`` max score of the optimum over the pairs (module doc); the certified gap
    is the dual bound less the total found, relative to the max score (<= gap), 0 where the
    slot was solved exactly: the auction ran out of its bids, or more UAVs than sensors are
    linked (no bid then: ``bids`` 0)."""
    cand, score = best_candidates(np.asarray(cand, dtype=np.int64),
                                  np.asarray(score, dtype=np.float64))
    cand, score = np.ascontiguousarray(cand), np.ascontiguousarray(score)
    n = cand.shape[0]
    ok = (cand >= 0) & (score > 0)
    if n == 0 or not ok.any():
        return np.full(n, -1, dtype=np.int64), 0.0, 0
    if n > linked_sensors(cand[ok], num_sensors):  # more UAVs than sensors in reach: bids
        return exact_assignment(cand, score, num_sensors), 0.0, 0  # would only fight
    top = float(score[ok].max())
    eps = gap * top / n
    sensor, price, bids, done = _auction(cand, score, num_sensors, eps, BIDS_PER_UAV * n)
    if not done:
        return exact_assignment(cand, score, num_sensors), 0.0, bids
    got = sensor >= 0
    total = float(np.take_along_axis(score, np.argmax(cand == sensor[:, None], axis=1)[:, None],
                                     axis=1)[got, 0].sum())
    # dual: u_i = max(0, max_j w_ij - psi_j) and psi are feasible, so OPT <= sum u + sum psi
    net = np.where(ok, score - price[np.where(cand >= 0, cand, 0)], 0.0)
    dual = float(np.maximum(net.max(axis=1), 0.0).sum() + price.sum())
    return sensor, max(dual - total, 0.0) / top, bids
