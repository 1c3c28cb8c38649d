"""The per-sensor dynamic programmes of the Lagrangian bound (:mod:`rl.bound`), compiled.

Sensor j's relaxed problem over slots t = 1..T: its age state after slot t - 1 is "never
refreshed" (age A_j(0) + (t - 1) dt) or "refreshed k slots ago" (age k dt); in slot t it buys a
success probability r at the price c_t(r) of the cheapest fractional knapsack of UAV polls
(UAV i sells r in pieces of length p_ijt at the unit price lam_it / p_ijt, at most 1 in all),
and pays w x its age after the slot's update (w = 1 / (J T)). With G the gain of a refresh
(the grown state's cost-to-go less the fresh one's, this slot's age included),
min_r [c_t(r) - r G] = -sum_k len_k (G - rho_k)^+ over the pieces sorted by price rho_k.

``tau`` > 0 replaces (.)^+ by its Huber smoothing (a smooth objective for the optimiser); the
bound itself is always evaluated with ``tau`` = 0. The gradient of the value in lam_it is the
expected fraction of UAV i's poll that sensor j buys in slot t under the optimal choice.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np


@numba.njit(cache=True)
def _schedule(t: int, lam: np.ndarray, lam_min: float, lam_arg: int, cand: np.ndarray,
              clink: np.ndarray, tail_len: float, tail_link: float, price: np.ndarray,
              length: np.ndarray, owner: np.ndarray, slope: np.ndarray) -> int:
    """One sensor's price schedule in slot ``t`` (row t of its (T, .) arrays, indexed in
    place: views made per slot cost more than the schedule): its candidate UAVs (the M best
    links, ``cand``/``clink``) as pieces of length link at the price lam_i / link_i, and every
    other UAV merged into one piece of their total link ``tail_len`` at the price min_i lam_i
    / ``tail_link`` (``tail_link`` the best link among them: cheaper than each of them, so
    still a relaxation); in ascending price, truncated at a total of 1. ``slope``: each
    piece's d price / d lam of its ``owner``. Returns the count."""
    m = cand.shape[1]
    n = 0  # the pieces, unsorted: then selected cheapest first until they total 1
    for q in range(m + 1):  # the candidates, then the merged tail
        if q < m:
            c = clink[t, q]
            if c <= 0.0:
                continue
            who = cand[t, q]
            price[t, n], length[t, n], owner[t, n], slope[t, n] = lam[t, who] / c, c, who, 1.0 / c
        else:
            if tail_len <= 0.0 or tail_link <= 0.0:
                break
            price[t, n], length[t, n] = lam_min / tail_link, tail_len
            owner[t, n], slope[t, n] = lam_arg, 1.0 / tail_link
        n += 1
    total = 0.0
    for k in range(n):  # selection of the cheapest remaining (ties: the first), truncated
        if total >= 1.0:
            return k
        best = k
        for q in range(k + 1, n):
            if price[t, q] < price[t, best]:
                best = q
        if best != k:  # move it to k, shifting the ones between (the sort stays stable)
            rho, ln, who, dp = price[t, best], length[t, best], owner[t, best], slope[t, best]
            for q in range(best, k, -1):
                price[t, q], length[t, q] = price[t, q - 1], length[t, q - 1]
                owner[t, q], slope[t, q] = owner[t, q - 1], slope[t, q - 1]
            price[t, k], length[t, k], owner[t, k], slope[t, k] = rho, ln, who, dp
        length[t, k] = min(length[t, k], 1.0 - total)
        total += length[t, k]
    return n


@numba.njit(cache=True)
def _sensor(lam: np.ndarray, lam_min: np.ndarray, lam_arg: np.ndarray, cand: np.ndarray,
            clink: np.ndarray, tail_len: np.ndarray,
            tail_link: np.ndarray, a0: float, dt: float, w: float, tau: float, cap: int,
            grad: np.ndarray, gains: np.ndarray, want_grad: bool, want_gains: bool) -> float:
    """One sensor's DP over slots 1..T: returns its value from slot 1; adds its poll
    fractions into ``grad`` (T, I) when ``want_grad``; writes its gains G_t(state) into
    ``gains`` (T, min(cap, T - 1) + 1; state 0 = never refreshed, k = refreshed k slots ago)
    when ``want_gains``. The states refreshed ``cap`` or more slots ago are one, charged
    cap dt (:func:`dual`'s ``age_cap``; exact when cap >= T)."""
    slots, m = cand.shape
    price = np.empty((slots, m + 1))
    length = np.empty((slots, m + 1))
    owner = np.empty((slots, m + 1), dtype=np.int64)
    slope = np.empty((slots, m + 1))  # d price / d lam_owner
    count = np.empty(slots, dtype=np.int64)
    for t in range(slots):
        count[t] = _schedule(t, lam, lam_min[t], lam_arg[t], cand, clink, tail_len[t],
                             tail_link[t], price, length, owner, slope)
    keep = want_grad or want_gains
    cap = max(1, min(cap, slots))
    g_tab = np.zeros((slots, min(cap, slots - 1) + 1)) if keep else np.zeros((1, 1))
    fresh = np.zeros(cap + 2)  # V_{t+1}(k), k = 1..min(t, cap) (index k)
    never = never_new = 0.0  # V_{t+1}(never refreshed)
    for t in range(slots - 1, -1, -1):  # slot t + 1 of 1..T
        c_fresh = dt * w + fresh[1]
        n = count[t]
        for k in range(min(t, cap) + 1):  # k = 0: never refreshed (age A0 + (t + 1) dt
            # after the slot); else refreshed k slots ago (age (k + 1) dt after the slot,
            # charged at most cap dt: with cap < T the states from cap on are merged)
            nk = min(k + 1, cap)
            stay = (a0 + (t + 1) * dt) * w + never if k == 0 else nk * dt * w + fresh[nk]
            g = stay - c_fresh
            if keep:
                g_tab[t, k] = g
            val = 0.0  # min_r [c(r) - r g] = -sum_k len_k h(g - price_k)
            for q in range(n):
                u = g - price[t, q]
                if u <= 0.0:
                    break
                if tau > 0.0 and u < tau:
                    val -= length[t, q] * 0.5 * u * u / tau
                else:
                    val -= length[t, q] * (u - 0.5 * tau)
            if k == 0:
                never_new = stay + val
            else:
                fresh[k] = stay + val
        never = never_new
    if want_gains:
        gains[:, :] = g_tab
    if want_grad:  # the state distribution under the optimal choice, forward in time
        mass = np.zeros(cap + 1)
        nxt = np.zeros(cap + 1)
        mass[0] = 1.0
        for t in range(slots):
            nxt[:] = 0.0
            for s in range(min(t, cap) + 1):
                mu = mass[s]
                if mu <= 0.0:
                    continue
                g = g_tab[t, s]
                r = 0.0
                for q in range(count[t]):
                    u = g - price[t, q]
                    if u <= 0.0:
                        break
                    dh = u / tau if tau > 0.0 and u < tau else 1.0
                    r += length[t, q] * dh
                    i = owner[t, q]
                    grad[t, i] += mu * length[t, q] * dh * slope[t, q]
                nxt[1] += mu * r
                nxt[0 if s == 0 else min(s + 1, cap)] += mu * (1.0 - r)
            mass[:] = nxt
    return never


@numba.njit(cache=True)
def _batch(lam: np.ndarray, cand: np.ndarray, clink: np.ndarray, tail_len: np.ndarray,
           tail_link: np.ndarray, a0: np.ndarray, dt: float, w: float,
           tau: float, cap: int, want_grad: bool, want_gains: bool
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Values (B,), gradients (B, T, I) and (if wanted) gains (B, J, T, min(cap, T - 1) + 1)
    of B episodes."""
    n_ep, n_sensor, slots, _ = cand.shape
    n_uav = lam.shape[2]
    value = np.zeros(n_ep)
    grad = np.zeros((n_ep, slots, n_uav) if want_grad else (n_ep, 1, 1))
    cols = min(max(1, cap), slots - 1) + 1
    gains = np.zeros((n_ep, n_sensor, slots, cols) if want_gains else (n_ep, 1, 1, 1))
    for b in range(n_ep):
        lam_min = np.empty(slots)
        lam_arg = np.empty(slots, dtype=np.int64)
        for t in range(slots):
            lam_arg[t] = np.argmin(lam[b, t])
            lam_min[t] = lam[b, t, lam_arg[t]]
        total = 0.0
        for j in range(n_sensor):
            total += _sensor(lam[b], lam_min, lam_arg, cand[b, j], clink[b, j], tail_len[b, j],
                             tail_link[b, j], a0[b, j], dt, w, tau, cap, grad[b],
                             gains[b, j], want_grad, want_gains)
        value[b] = total - lam[b].sum()
        if want_grad:
            grad[b] -= 1.0
    return value, grad, gains


@dataclass(frozen=True)
class Schedule:
    """Each sensor's candidate sellers per slot, fixed while the multipliers change:
    ``cand`` (B, J, T, M) the M UAVs of the best link bounds, ``clink`` (B, J, T, M) those
    bounds (success probabilities), ``tail_len`` (B, J, T) the sum of the other UAVs' bounds
    and ``tail_link`` (B, J, T) the largest of them (0 where I <= M)."""

    cand: np.ndarray
    clink: np.ndarray
    tail_len: np.ndarray
    tail_link: np.ndarray

    @property
    def shape(self) -> tuple[int, int, int]:
        """(B, J, T)."""
        return self.tail_len.shape


@numba.njit(cache=True)
def _build(dist: np.ndarray, reach: np.ndarray, table: np.ndarray, step: float, m: int
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Candidate links (B, J, T, M), tail sums and tail maxima (B, J, T) from the sorted
    start distances ``dist`` (B, J, I) by a link table read at the grid point below."""
    n_ep, n_sensor, n_uav = dist.shape
    slots, last = reach.shape[0], table.shape[0] - 1
    clink = np.zeros((n_ep, n_sensor, slots, m))
    tail_len = np.zeros((n_ep, n_sensor, slots))
    tail_link = np.zeros((n_ep, n_sensor, slots))
    for b in range(n_ep):
        for j in range(n_sensor):
            for t in range(slots):
                for i in range(n_uav):
                    d = max(0.0, dist[b, j, i] - reach[t])
                    p = table[min(int(d / step), last)]
                    if i < m:
                        clink[b, j, t, i] = p
                    else:
                        if i == m:
                            tail_link[b, j, t] = p
                        tail_len[b, j, t] += p
    return clink, tail_len, tail_link


def schedule(start_dist: np.ndarray, reach: np.ndarray, table: np.ndarray, step: float,
             candidates: int = 8) -> Schedule:
    """The :class:`Schedule` of B episodes with start distances ``start_dist`` (B, I, J) and
    per-slot reaches ``reach`` (T,), m: UAV i's link bound on sensor j in slot t is
    ``table[floor(max(0, d_ij - reach_t) / step)]``, ``table`` a decreasing link table on a
    grid of ``step`` m (read at the grid point below the distance: an upper bound). Every UAV
    has the same reach, so the nearest are the best links in every slot."""
    n_uav, slots = start_dist.shape[1], reach.shape[0]
    m = min(candidates, n_uav)
    d = np.ascontiguousarray(start_dist.transpose(0, 2, 1), dtype=float)  # (B, J, I)
    order = np.argsort(d, axis=2, kind="stable")
    dist = np.take_along_axis(d, order, axis=2)
    clink, tail_len, tail_link = _build(dist, np.asarray(reach, dtype=float),
                                        np.asarray(table, dtype=float), float(step), m)
    cand = np.broadcast_to(order[:, :, None, :m], order.shape[:2] + (slots, m))
    return Schedule(cand=np.ascontiguousarray(cand, dtype=np.int64), clink=clink,
                    tail_len=tail_len, tail_link=tail_link)


def _run(sched: Schedule, lam: np.ndarray, a0: np.ndarray, dt: float, tau: float,
         want_grad: bool, want_gains: bool, age_cap: int | None = None
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n_sensor, slots = sched.shape[1], sched.shape[2]
    cap = slots if age_cap is None else int(age_cap)
    if cap < 1:
        raise ValueError(f"age_cap = {age_cap} is out of range: allowed [1, inf]")
    return _batch(np.ascontiguousarray(lam, dtype=float), sched.cand, sched.clink,
                  sched.tail_len, sched.tail_link, np.ascontiguousarray(a0, dtype=float),
                  float(dt), 1.0 / (n_sensor * slots), float(tau), min(cap, slots), want_grad,
                  want_gains)


def dual(sched: Schedule, lam: np.ndarray, a0: np.ndarray, dt: float, *, tau: float = 0.0,
         grad: bool = True, age_cap: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(B,) the Lagrangian dual of each episode (with ``tau`` = 0 a lower bound on its
    expected average AoI) and (B, T, I) its (super)gradient in the multipliers ``lam``
    (B, T, I) >= 0, the prices of each UAV's one poll per slot; ``a0`` (B, J) the initial
    ages, s; ``dt`` the slot, s. ``age_cap`` = K < T charges every sensor refreshed K or
    more slots ago K dt, merging those states: a further relaxation (each cost only falls,
    and the merged states then have the same future) that makes a DP O(T K) instead of
    O(T^2), for long horizons; None (exact) by default."""
    value, g, _ = _run(sched, lam, a0, dt, tau, grad, False, age_cap)
    return value, g


def gains(sched: Schedule, lam: np.ndarray, a0: np.ndarray, dt: float) -> np.ndarray:
    """(B, J, T, T) float32: the exact DP's gain of a refresh in slot t + 1 from each pre-slot
    state (index 0: never refreshed; k: refreshed k slots ago), at the multipliers ``lam``."""
    return _run(sched, lam, a0, dt, 0.0, False, True)[2].astype(np.float32)
