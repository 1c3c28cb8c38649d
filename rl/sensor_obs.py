"""The sensor-centric observation of the learners and their per-UAV reward.

Each UAV i sees, for every sensor j, a row of ``SENSOR_FEATURES`` (what a UAV knows from the
paper's beacons: the sensors' positions, their ages, the other UAVs' choices), and one row of
``CONTEXT_FEATURES`` about itself. As one flat float32 vector per UAV (the layout a
PettingZoo ``Box`` carries, and what the rollout buffers store):

    obs[i] = [x_i1 (F), x_i2 (F), ..., x_iJ (F), context_i (C)]      length J F + C

so ``obs[..., :J*F].reshape(..., J, F)`` recovers the per-sensor rows. Every entry is scaled to
about [-1, 1]. The features, with ``A_j`` the age, ``S_j`` the newest sample's age (0 under
generate-at-will), ``p_ij`` the link probability from UAV i's position, ``scale`` the largest
age an episode can reach:

- ``age`` A_j / scale; ``residual`` (A_j - S_j) / scale, the age a delivery removes;
- ``link`` p_ij; ``gain`` c_poll p_ij (A_j - S_j) / scale, the expected age removed by polling
  j from here while hovering (the max-weight score);
- ``dx``, ``dy``, ``dist``: sensor j relative to UAV i, / L;
- ``closer``: the share of the other UAVs that are closer to sensor j than UAV i (0: UAV i is
  the nearest, its Voronoi cell holds j), from the positions the beacons carry;
- ``others``: the share of the other UAVs that chose j (their last polls, or given claims);
  ``outbid``: 1 when some other UAV that chose j has
  a better link to it than UAV i (it would keep j under the announce rule);
- the **assignment** of this slot, which every UAV can compute alone because it is a
  deterministic function of what all of them observe (every position from the beacons, every
  age): the max-weight assignment of UAVs to distinct sensors on the scores w_ij of the
  assignment weight (``heuristics.matching_weight``, :mod:`rl.indices`; p_ij (A_j - S_j) for
  ``linear``) (:func:`rl.heuristics.matching_schedule`, the ``matching`` heuristic's), and its
  minimal dual prices (:func:`assignment_prices`). ``assigned``: 1 on the sensor the
  assignment gives UAV i; ``price`` psi_j / unit, the least price of sensor j that supports
  the assignment (what the other UAVs would lose if the holder of j took it: its VCG payment;
  0 for a sensor nobody holds); ``slack`` (u_i + psi_j - w_ij) / unit, what UAV i's taking j
  instead costs at those prices (0 on its own sensor). The unit is the weight's largest score
  (:func:`rl.indices.feature_unit`: ``scale`` for ``linear``, h_max (h_max + 2) for
  ``maxweight``, ...), so these lie in [0, 1] whatever the weight.

Context: own position / L, t / T, the continuous mean field of the others' last actions (mean
cos and sin of the heading while moving, mean speed / v_max), the mean age / scale, own last
speed / v_max, and ``surplus`` u_i / unit = (W* - W*_{-i}) / unit, UAV i's marginal value to
the assignment (the matched weight with it minus without it).

All arrays are built with numpy over the whole batch (B, I, J) at once, no Python loops.
"""

from __future__ import annotations

import numpy as np

from rl.core import SwarmCore
from rl.heuristics import matching_schedule
from rl.indices import DEFAULT_WEIGHT, AssignmentWeight, feature_unit, make_weight

SENSOR_FEATURES = ("age", "residual", "link", "gain", "dx", "dy", "dist", "closer", "others",
                   "outbid", "assigned", "price", "slack")
CONTEXT_FEATURES = ("x", "y", "t", "mf_cos", "mf_sin", "mf_speed", "mean_age", "own_speed",
                    "surplus")
# The features that carry the other UAVs' choices (zeroed when the mean field is switched off).
MEAN_FIELD_SENSOR = ("closer", "others", "outbid")
MEAN_FIELD_CONTEXT = ("mf_cos", "mf_sin", "mf_speed")
# The assignment's features by group (``ppo.assignment`` names the groups a network sees).
ASSIGNMENT_GROUPS: dict[str, tuple[str, ...]] = {"assigned": ("assigned",),
                                                 "prices": ("price", "slack", "surplus")}


def obs_size(num_sensors: int) -> int:
    """Length of one UAV's flat sensor-centric observation."""
    return num_sensors * len(SENSOR_FEATURES) + len(CONTEXT_FEATURES)


def split_sensor_observation(obs, num_sensors: int | None = None):
    """(rows (..., J, F), context (..., C)) of flat observations (..., J F + C), numpy or
    torch; J is read from the width when ``num_sensors`` is not given."""
    n_feat = len(SENSOR_FEATURES)
    j = ((obs.shape[-1] - len(CONTEXT_FEATURES)) // n_feat if num_sensors is None
         else num_sensors)
    rows = obs[..., : j * n_feat].reshape(*obs.shape[:-1], j, n_feat)
    return rows, obs[..., j * n_feat:]


def closer_share(dist: np.ndarray) -> np.ndarray:
    """(B, I, J) the share of the other UAVs closer to each sensor than UAV i: its rank among
    the UAVs by distance to the sensor (0 = nearest), by one sort along the UAV axis (memory
    B I J, not B I^2 J; exact ties, which continuous positions make improbable, are ranked in
    index order)."""
    n = dist.shape[1]
    rank = np.empty(dist.shape, dtype=np.int64)
    np.put_along_axis(rank, np.argsort(dist, axis=1, kind="stable"),
                      np.arange(n)[None, :, None], axis=1)
    return rank / max(n - 1, 1)


def choice_features(choice: np.ndarray, link: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(``others``, ``outbid``), each (B, I, J), from every UAV's chosen sensor ``choice``
    (B, I) (-1: none) and the links ``link`` (B, I, J)."""
    b, n, j = link.shape
    chose = np.zeros((b, n, j), dtype=bool)
    has = choice >= 0
    bi = np.nonzero(has)
    chose[bi[0], bi[1], choice[has]] = True
    count = chose.sum(axis=1, keepdims=True)  # (B, 1, J)
    others = (count - chose) / max(n - 1, 1)
    # Best and second-best link among the UAVs that chose j: UAV i is outbid on j when the
    # best link among the *others* that chose j beats its own.
    claimed_link = np.where(chose, link, -1.0)
    order = np.sort(claimed_link, axis=1)
    best, second = order[:, -1:, :], (order[:, -2:-1, :] if n > 1 else np.full_like(
        order[:, -1:, :], -1.0))
    best_other = np.where(chose & (claimed_link >= best), second, best)
    outbid = best_other > link
    return others.astype(np.float32), outbid.astype(np.float32)


def assignment_prices(weight: np.ndarray, sensor: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The least dual prices of an optimal assignment ``sensor`` (B, I) on weights ``weight``
    (B, I, J): (``price`` (B, J) psi_j >= 0, 0 where no UAV holds j; ``surplus`` (B, I) u_i =
    w_i,a(i) - psi_a(i); ``slack`` (B, I, J) u_i + psi_j - w_ij >= 0, 0 on a(i)).

    Prices support the assignment when no UAV prefers another sensor at them, u_i >= w_ij -
    psi_j, i.e. psi_j >= max_k (w_kj - u_k). Iterating that bound from psi = 0 is Bellman-Ford
    on the assignment's exchange graph (no positive cycle when it is optimal): at most I + 1
    passes of (B, I, J) each, usually two or three. The least prices are the buyer-optimal
    point of the assignment game (Shapley and Shubik 1971; Leonard 1983), where each UAV's
    surplus u_i is its marginal value W* - W*_{-i} and psi_a(i) its VCG payment. (With I > J
    the rounds of :func:`~rl.heuristics.matching_schedule` share sensors; the same passes
    then give prices of the shared assignment, the slack clipped at 0.)"""
    b, n, j = weight.shape
    rows = np.arange(b)[:, None]
    own = np.take_along_axis(weight, sensor[..., None], axis=-1)[..., 0]  # (B, I)
    held = np.zeros((b, j), dtype=bool)
    held[rows, sensor] = True
    price = np.zeros((b, j))
    for _ in range(n + 1):
        surplus = own - price[rows, sensor]
        bound = np.where(held, np.maximum((weight - surplus[..., None]).max(axis=1), 0.0), 0.0)
        if np.array_equal(bound, price):
            break
        price = bound
    surplus = own - price[rows, sensor]
    slack = np.maximum(surplus[..., None] + price[:, None, :] - weight, 0.0)
    return price, surplus, slack


def stateless_default(weight: AssignmentWeight | None, core: SwarmCore) -> AssignmentWeight:
    """``weight``, or a fresh default weight reset at this state when None (right for the
    stateless weights of :data:`rl.indices.WEIGHTS`; a stateful one must be passed, reset by
    its owner at each episode start)."""
    if weight is not None:
        return weight
    fresh = make_weight(DEFAULT_WEIGHT)
    fresh.reset(core)
    return fresh


def assignment_features(core: SwarmCore, link: np.ndarray,
                        weight: AssignmentWeight | None = None
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(``assigned`` (B, I, J), ``price`` (B, I, J), ``slack`` (B, I, J), ``surplus`` (B, I)),
    in the weight's feature unit (:func:`rl.indices.feature_unit`), of this slot's max-weight
    assignment on the scores of ``weight`` (default: :data:`rl.indices.DEFAULT_WEIGHT`): the
    ``matching`` heuristic's assignment, which each UAV computes from what it observes."""
    weight = stateless_default(weight, core)
    score = weight.score(core, link)
    sensor = matching_schedule(score, link)
    weight = score / feature_unit(weight, core, score)
    b, n, j = link.shape
    assigned = np.zeros((b, n, j))
    np.put_along_axis(assigned, sensor[..., None], 1.0, axis=-1)
    price, surplus, slack = assignment_prices(weight, sensor)
    return assigned, np.broadcast_to(price[:, None, :], (b, n, j)), slack, surplus


def sensor_observation(core: SwarmCore, choice: np.ndarray | None = None,
                       weight: AssignmentWeight | None = None) -> np.ndarray:
    """(B, I, J F + C) float32 flat observations (layout in the module doc). ``choice``: the
    other UAVs' announced sensors (B, I), default their last polls; ``weight``: the
    assignment's (:func:`assignment_features`)."""
    st, sc = core.state, core.scenario
    b, n, j = core.batch_size, core.num_uavs, core.num_sensors
    scale = core.aoi_scale
    dist = core.distances()
    link = core.p_link(dist)
    age = np.broadcast_to((st.aoi / scale)[:, None, :], (b, n, j))
    resid = np.broadcast_to((core.residual_age() / scale)[:, None, :], (b, n, j))
    rel = (core.sensors[None, None, :, :] - st.pos[:, :, None, :]) / sc.area
    others, outbid = choice_features(st.sensor if choice is None else choice, link)
    assigned, price, slack, surplus = assignment_features(core, link, weight)
    rows = np.stack([age, resid, link, sc.poll_capacity * link * resid, rel[..., 0],
                     rel[..., 1], dist / sc.area, closer_share(dist), others, outbid,
                     assigned, price, slack], axis=-1)
    mf = core.mean_field()[..., :3]  # (B, I, 3): the continuous part of the mean field
    ctx = np.concatenate([
        st.pos / sc.area, np.full((b, n, 1), st.t / sc.episode_slots), mf,
        np.broadcast_to((st.aoi.mean(axis=1) / scale)[:, None, None], (b, n, 1)),
        (st.speed / sc.v_max)[..., None], surplus[..., None]], axis=-1)
    with np.errstate(under="ignore"):  # e.g. a speed of 1e-50 v_max is 0 in float32, rightly
        rows, ctx = rows.astype(np.float32), ctx.astype(np.float32)
    return np.concatenate([rows.reshape(b, n, j * len(SENSOR_FEATURES)), ctx], axis=-1)


def delivery_counts(sensor: np.ndarray, success: np.ndarray, num_sensors: int) -> np.ndarray:
    """(B, J) how many UAVs delivered sensor j this slot (``sensor``, ``success``: (B, I))."""
    b, n = sensor.shape
    counts = np.zeros((b, num_sensors), dtype=np.int64)
    rows = np.broadcast_to(np.arange(b)[:, None], (b, n))
    np.add.at(counts, (rows[success], sensor[success]), 1)
    return counts


def difference_reward(residual_before: np.ndarray, sensor: np.ndarray, success: np.ndarray,
                      scale: float) -> np.ndarray:
    """(B, I) the exact one-slot counterfactual of the team cost, per UAV: how much lower the
    sum of the ages is after the slot because UAV i polled (in units of ``scale``).

    UAV i's delivery of sensor j sets A_j to S_j + dt instead of A_j + dt, so it removes
    ``residual_before`` (A_j - S_j) from the sum, unless another UAV delivered j as well, in
    which case removing UAV i changes nothing. ``residual_before``: (B, J) before the slot."""
    b, n = sensor.shape
    delivered = delivery_counts(sensor, success, residual_before.shape[1])
    rows = np.broadcast_to(np.arange(b)[:, None], (b, n))
    alone = success & (delivered[rows, sensor] == 1)
    return np.where(alone, residual_before[rows, sensor], 0.0) / scale


def lasting_reward(credit: np.ndarray, sensor: np.ndarray, delivered: np.ndarray,
                   gamma: float) -> np.ndarray:
    """(T, I, B) the exact counterfactual of the episode's (gamma-discounted) team cost, per
    UAV and slot: the one-slot difference reward ``credit`` (T, I, B) times the discounted
    number of slots its removal lasts, up to the next delivery of that sensor by anyone (or
    the horizon), sum_{s=t}^{t_next-1} gamma^(s-t).

    Why: a delivery at slot t lowers A_j by its removal in every slot until j is delivered
    again (then both ages restart at S_j + dt), so the one-slot credit alone sums, undiscounted,
    to minus the ages at the horizon, not to the episode's AoI. ``sensor``: (T, I, B) the UAVs'
    sensors; ``delivered``: (T, B, J) whether j was delivered at slot t."""
    steps, _, batch = credit.shape
    following = np.full(delivered.shape[1:], steps)  # (B, J) the next delivery's slot
    cols = np.arange(batch)[None, :]
    out = np.empty_like(credit)
    for t in range(steps - 1, -1, -1):
        lasts = following[cols, sensor[t]] - t  # (I, B) slots the removal lasts
        weight = lasts if gamma == 1.0 else (1.0 - gamma ** lasts) / (1.0 - gamma)
        out[t] = credit[t] * weight
        following[delivered[t]] = t
    return out


def reach_potential(core: SwarmCore) -> np.ndarray:
    """(B, I) Phi_i = sum_j (A_j - S_j) p_ij / scale: the age within UAV i's reach from where
    it is, the potential of the optional potential-based shaping (``ppo.shaping``)."""
    link = core.p_link(core.distances())
    return np.einsum("bij,bj->bi", link, core.residual_age()) / core.aoi_scale
