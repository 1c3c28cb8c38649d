"""The learners' sensor-centric observation on K candidates per UAV (``ppo.candidates = K``):
each UAV sees, and its network scores, only the K sensors it can best serve, so a slot costs
O(I K) network work instead of O(I J).

A UAV's candidates are its K best sensors by the max-weight gain c_poll p_ij (A_j - S_j) among
those within the link radius (p_link >= :data:`rl.neighbours.LINK_TOLERANCE`, from the Verlet
lists of :mod:`rl.neighbours`; a UAV with fewer in reach is topped up with its nearest sensors
beyond it), and the sensor the slot's assignment gives it is always among them. Their rows
carry the features of :mod:`rl.sensor_obs` with the same meaning and scale, computed on the
candidates alone:

- ``closer`` from a k-d tree over the UAVs (how many others lie within d_ij of sensor j);
- ``others`` and ``outbid`` from every UAV's choice and its link to it (per-sensor counts and
  best links, O(I));
- ``assigned`` from the assignment on the neighbour lists (:mod:`rl.sparse_assignment`).

The dual prices (``price``, ``slack``, ``surplus``) are not computed here (they are zero, and
``ppo.candidates`` refuses the ``prices`` group, so no network sees them).
"""

from __future__ import annotations

import weakref

import numpy as np
from scipy.spatial import cKDTree

from rl.core import SwarmCore
from rl.neighbours import LINK_TOLERANCE, NeighbourLists, link_radius
from rl.sparse_assignment import sparse_matching_schedule

_LISTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # core -> its Verlet lists


def _lists(core: SwarmCore) -> NeighbourLists:
    if core not in _LISTS:
        _LISTS[core] = NeighbourLists(core.sensors, link_radius(core.p_link, LINK_TOLERANCE))
    return _LISTS[core]


def _top_up(core: SwarmCore, index: np.ndarray, k: int) -> np.ndarray:
    """Rows with fewer than K entries completed with their nearest sensors not yet in them."""
    short = (index >= 0).sum(axis=-1) < k
    if not short.any():
        return index
    width = max(index.shape[-1], k)
    out = np.full((*index.shape[:2], width), -1, dtype=np.int64)
    out[..., :index.shape[-1]] = index
    near = np.atleast_2d(_lists(core).tree.query(core.state.pos[short],
                                                 k=min(2 * k, core.num_sensors))[1])
    for row, (b, i) in enumerate(zip(*np.nonzero(short), strict=True)):
        have = out[b, i][out[b, i] >= 0]
        extra = [j for j in near[row] if j not in set(have)][: k - len(have)]
        out[b, i, len(have):len(have) + len(extra)] = extra
    return out


def candidates(core: SwarmCore, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(``cand`` (B, I, K) sensor indices, ``assigned`` (B, I) the assignment's sensor): each
    UAV's K best sensors by gain, its assigned one included (module doc)."""
    if k > core.num_sensors:
        raise ValueError(f"candidates = {k} exceeds the {core.num_sensors} sensors")
    near = _lists(core).update(core.state.pos)
    resid = core.residual_age()
    link = near.link(core.p_link)
    assigned = sparse_matching_schedule(near.index, link, resid)
    pool = _top_up(core, near.index, k)
    safe = np.where(pool >= 0, pool, 0)
    d = np.linalg.norm(core.state.pos[:, :, None, :] - core.sensors[safe], axis=-1)
    gain = np.where(pool >= 0, core.p_link(d) * np.take_along_axis(resid, safe.reshape(
        len(resid), -1), axis=1).reshape(pool.shape), -np.inf)
    lost = assigned < 0
    if lost.any():  # no sensor in reach: the nearest one, as the sparse matching polls
        assigned[lost] = _lists(core).tree.query(core.state.pos[lost])[1]
    gain[pool == assigned[..., None]] = np.inf  # the assigned sensor always makes the cut
    top = np.argsort(-gain, axis=-1, kind="stable")[..., :k]
    return np.take_along_axis(pool, top, axis=-1), assigned


def closer_counts(core: SwarmCore, cand: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """(B, I, K) how many other UAVs lie strictly closer to sensor cand[b, i, k] than UAV i."""
    out = np.empty(cand.shape)
    for b in range(core.batch_size):
        tree = cKDTree(core.state.pos[b])
        pts = core.sensors[cand[b]].reshape(-1, 2)
        radius = dist[b].reshape(-1) * (1.0 - 1e-9)  # strictly closer: UAV i itself excluded
        out[b] = tree.query_ball_point(pts, radius, return_length=True).reshape(cand.shape[1:])
    return out


def choice_counts(core: SwarmCore, cand: np.ndarray, link: np.ndarray, choice: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(``others`` (B, I, K) the share of the other UAVs that chose each candidate, ``outbid``
    (B, I, K) 1 where another UAV that chose it has a better link to it), as
    :func:`rl.sensor_obs.choice_features` on every sensor."""
    b, n, _ = cand.shape
    j = core.num_sensors
    has = choice >= 0
    rows = np.broadcast_to(np.arange(b)[:, None], choice.shape)
    count = np.zeros((b, j))
    np.add.at(count, (rows[has], choice[has]), 1.0)
    chosen_link = np.where(has, core.p_link(np.linalg.norm(
        core.state.pos - core.sensors[np.where(has, choice, 0)], axis=-1)), -1.0)
    # best and second-best link among each sensor's choosers: one sort by (sensor, link)
    key = (rows * j + np.where(has, choice, 0))[has]
    lk = chosen_link[has]
    order = np.lexsort((lk, key))
    key, lk = key[order], lk[order]
    last = np.r_[key[1:] != key[:-1], len(key) > 0][:len(key)]  # each group's best
    best = np.full(b * j, -1.0)
    second = np.full(b * j, -1.0)
    best[key[last]] = lk[last]
    prev = np.flatnonzero(last) - 1
    ok = (prev >= 0) & (key[np.maximum(prev, 0)] == key[last])
    second[key[last][ok]] = lk[prev[ok]]
    best, second = best.reshape(b, j), second.reshape(b, j)
    own = (choice[..., None] == cand)  # (B, I, K): UAV i chose this candidate itself
    count_c = np.take_along_axis(count, cand.reshape(b, -1), axis=1).reshape(cand.shape)
    others = (count_c - own) / max(n - 1, 1)
    best_c = np.take_along_axis(best, cand.reshape(b, -1), axis=1).reshape(cand.shape)
    second_c = np.take_along_axis(second, cand.reshape(b, -1), axis=1).reshape(cand.shape)
    mine = chosen_link[..., None]
    best_other = np.where(own & (mine >= best_c), second_c, best_c)
    return others, (best_other > link).astype(float)


def topk_observation(core: SwarmCore, k: int, choice: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(obs (B, I, K F + C) float32, cand (B, I, K)): the layout of
    :func:`rl.sensor_obs.sensor_observation` on each UAV's K candidates (module doc); row k of
    UAV i is sensor cand[b, i, k], the index its sensor-scoring head's choice k stands for."""
    st, sc = core.state, core.scenario
    b, n = core.batch_size, core.num_uavs
    scale = core.aoi_scale
    cand, assigned = candidates(core, k)
    flat = cand.reshape(b, -1)
    diff = core.sensors[cand] - st.pos[:, :, None, :]
    rel = diff / sc.area
    dist = np.sqrt(np.einsum("bikx,bikx->bik", diff, diff))
    link = core.p_link(dist)
    age = np.take_along_axis(st.aoi, flat, axis=1).reshape(cand.shape) / scale
    resid = np.take_along_axis(core.residual_age(), flat, axis=1).reshape(cand.shape) / scale
    others, outbid = choice_counts(core, cand, link, st.sensor if choice is None else choice)
    zero = np.zeros(cand.shape)
    rows = np.stack([age, resid, link, sc.poll_capacity * link * resid, rel[..., 0],
                     rel[..., 1], dist / sc.area, closer_counts(core, cand, dist) / max(n - 1, 1),
                     others, outbid, (cand == assigned[..., None]).astype(float), zero, zero],
                    axis=-1).astype(np.float32)
    mf = _motion_field(core)
    ctx = np.concatenate([
        st.pos / sc.area, np.full((b, n, 1), st.t / sc.episode_slots), mf,
        np.broadcast_to((st.aoi.mean(axis=1) / scale)[:, None, None], (b, n, 1)),
        (st.speed / sc.v_max)[..., None], np.zeros((b, n, 1))], axis=-1).astype(np.float32)
    return np.concatenate([rows.reshape(b, n, -1), ctx], axis=-1), cand


def _motion_field(core: SwarmCore) -> np.ndarray:
    """(B, I, 3) the continuous mean field of the others' last actions, as the first three
    entries of :meth:`SwarmCore.mean_field` (without its (B, I, J) one-hot part)."""
    st, n = core.state, core.num_uavs
    moving = st.speed > 0
    cont = np.stack([np.cos(st.heading) * moving, np.sin(st.heading) * moving,
                     st.speed / core.scenario.v_max], axis=-1)
    return (cont.sum(axis=1, keepdims=True) - cont) / max(n - 1, 1)
