"""Long horizons for the bound (docs/model.md §4c, "Long horizons"): one UAV hovering over J
sensors of fixed links p_j, the setting of Kadota, Sinha, Uysal-Biyikoglu, Singh and Modiano
(IEEE/ACM ToN 2018), whose lower bound L_B = [(sum_j sqrt(1/p_j))^2 + J] / (2J) slots holds
for this project's ages unchanged (A <- dt on a delivery, else A + dt, scored after the
update: their h <- 1 else h + 1).

- :func:`kadota_lb` is that steady-state bound; :func:`kadota_lb_finite` its finite-horizon
  form from ages 0, which every policy obeys on a T-slot episode that starts with every age 0.
- :func:`stationary_dual` is the relaxation of :mod:`rl.bound` in steady state (one price
  per poll, every sensor on its optimal threshold policy): the limit of the finite-horizon
  dual as T grows, and at least L_B.
- :func:`horizon_duals` certifies the finite-horizon dual of long episodes: multipliers that
  vary in time, optimised on a shorter horizon and grafted onto the long one (start and end
  from the short solution, the steady-state price between), evaluated exactly by the capped
  DP of :func:`rl.bound_dp.dual` (any multipliers and any cap give a valid bound).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mfg.system.scenario import Scenario
from rl import bound, bound_dp


def kadota_lb(p: np.ndarray, dt: float) -> np.ndarray:
    """(...,) Kadota et al.'s L_B, s, of links ``p`` (..., J): [(sum sqrt(1/p))^2 + J]/(2J) dt."""
    p = np.asarray(p, dtype=float)
    j = p.shape[-1]
    return dt * (np.sqrt(1.0 / p).sum(axis=-1) ** 2 + j) / (2 * j)


def kadota_lb_finite(p: np.ndarray, slots: int, dt: float) -> np.ndarray:
    """(...,) L_B's form for T = ``slots`` slots from ages 0, s:
    [(sum sqrt(1/p))^2 T / (T + sum 1/p) + J] / (2J) dt. Why: a sensor delivered N times
    splits the T slots into N + 1 runs (the first from age 0, the last possibly empty), a run
    of L slots scoring 1 + ... + L, so by convexity its mean age is at least T/(2(N + 1)) + 1/2;
    E N_j = p_j E(polls of j) and the polls number at most T, so sum_j (E N_j) / p_j <= T;
    Jensen, then minimising sum_j T / (2 m_j) over m_j = E N_j + 1 subject to
    sum_j m_j / p_j <= T + sum_j 1/p_j gives the form. It tends to L_B as T grows."""
    p = np.asarray(p, dtype=float)
    j = p.shape[-1]
    s2 = np.sqrt(1.0 / p).sum(axis=-1) ** 2
    return dt * (s2 * slots / (slots + (1.0 / p).sum(axis=-1)) + j) / (2 * j)


def thresholds(p: np.ndarray, subsidy: float) -> np.ndarray:
    """(J,) the optimal threshold H_j >= 1 ("poll whenever the age h >= H") of each sensor at
    a price ``subsidy`` per poll, in slots: the least whole h whose Whittle index
    (p h / 2)(h + (2 - p)/p) (docs/model.md §4d) reaches the price."""
    b = (2.0 - p) / 2.0
    root = (-b + np.sqrt(b * b + 2.0 * p * subsidy)) / p
    return np.maximum(1.0, np.ceil(root - 1e-12))


def threshold_cost(p: np.ndarray, h: np.ndarray, subsidy: float) -> np.ndarray:
    """(J,) each sensor's long-run mean age plus price paid per slot, in slots, under the
    threshold ``h``: a renewal cycle costs a_H + C/p over b_H slots (docs/model.md §4d)."""
    a = h * (h + 1) / 2 + h * (1 - p) / p + (1 - p) / p ** 2
    return (a + subsidy / p) / (h - 1 + 1 / p)


@dataclass(frozen=True)
class Stationary:
    """The steady-state relaxation: ``value`` its dual at ``price`` (both in s; the price is
    per slot of the swarm's mean, mu), the best over constant prices to ``tol``."""

    value: float
    price: float


def stationary_dual(p: np.ndarray, dt: float, tol: float = 1e-10) -> Stationary:
    """max over mu >= 0 of (1/J) sum_j min_H cost_j(H; J mu) - mu, the relaxation in steady
    state (each sensor pays J mu per poll in the mean over sensors), by golden section on
    this concave function; the value is evaluated at the price found (a valid bound on every
    policy's long-run mean age, and at least L_B)."""
    p = np.asarray(p, dtype=float)
    j = len(p)

    def dual(mu: float) -> float:
        c = j * mu
        return float(threshold_cost(p, thresholds(p, c), c).mean()) - mu

    lo, hi = 0.0, 2.0 * float(kadota_lb(p, 1.0)) + 1.0 / float(p.min())
    golden = (math.sqrt(5.0) - 1.0) / 2.0
    while hi - lo > tol * max(1.0, hi):
        m1, m2 = hi - golden * (hi - lo), lo + golden * (hi - lo)
        if dual(m1) < dual(m2):
            lo = m1
        else:
            hi = m2
    mu = 0.5 * (lo + hi)
    return Stationary(value=dt * dual(mu), price=dt * mu)


def constant_price(sched: bound_dp.Schedule, a0: np.ndarray, scenario: Scenario,
                   guess: np.ndarray, *, steps: int = 30, age_cap: int | None = None,
                   spread: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """((B,) the best exact dual, (B,) its price) over multipliers constant in time and
    across UAVs, by bisection on the derivative's sign in log price within
    [guess / spread, spread guess]; every point evaluated is a valid bound."""
    b, slots, n_uav = len(guess), scenario.episode_slots, scenario.num_uavs
    lo, hi = np.log(guess / spread), np.log(guess * spread)
    best, arg = np.full(b, -np.inf), np.array(guess, dtype=float)
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        lam = np.broadcast_to(np.exp(mid)[:, None, None], (b, slots, n_uav))
        v, g = bound_dp.dual(sched, lam, a0, scenario.slot, age_cap=age_cap)
        better = v > best
        best, arg = np.where(better, v, best), np.where(better, np.exp(mid), arg)
        up = g.sum(axis=(1, 2)) > 0
        lo, hi = np.where(up, mid, lo), np.where(up, hi, mid)
    return best, arg


def graft(short: np.ndarray, slots: int, middle: np.ndarray) -> np.ndarray:
    """(B, T, I) multipliers for T = ``slots`` from ``short`` (B, T0, I) solved on T0 <= T
    slots: its first and last T0/2 slots at the start and end (rescaled by T0/T, the weight
    1/(J T) of a slot's age), ``middle`` (B,) between."""
    b, t0, n_uav = short.shape
    half = t0 // 2
    lam = np.broadcast_to(np.asarray(middle, dtype=float)[:, None, None],
                          (b, slots, n_uav)).copy()
    lam[:, :half] = short[:, :half] * t0 / slots
    lam[:, slots - (t0 - half):] = short[:, half:] * t0 / slots
    return lam


def varying_multipliers(scenario: Scenario, start_pos: np.ndarray, sensors: np.ndarray,
                        a0: np.ndarray, links: np.ndarray, *, iterations: int = 60,
                        age_cap: int | None = 500) -> bound.Solved:
    """Time-varying hover multipliers of ``scenario``'s episodes: L-BFGS on the exact dual
    (:func:`rl.bound.solve`) from the best constant price, itself found by bisection from
    the steady-state price of ``links`` (B, J), UAV 0's."""
    slots = scenario.episode_slots
    mu = np.array([stationary_dual(p, 1.0).price for p in links])  # per slot of the mean
    sched = bound.schedules(scenario, start_pos, sensors, flying=False)
    _, price = constant_price(sched, a0, scenario, mu / slots, age_cap=age_cap)
    lam0 = np.broadcast_to(price[:, None, None], (len(price), slots, scenario.num_uavs))
    return bound.solve(sched, a0, scenario, stages=(0.0,), iterations=iterations, lam0=lam0,
                       age_cap=age_cap)


@dataclass(frozen=True)
class HorizonDuals:
    """Certified duals (B,) of T-slot episodes, s: ``constant`` (the best constant price) and
    ``varying`` (time-varying multipliers grafted from a shorter horizon, or the constant
    where that is higher); ``age_cap`` the cap used."""

    constant: np.ndarray
    varying: np.ndarray
    age_cap: int | None


def horizon_duals(scenario: Scenario, start_pos: np.ndarray, sensors: np.ndarray,
                  a0: np.ndarray, links: np.ndarray, short: np.ndarray, *, steps: int = 12,
                  age_cap: int | None = 500) -> HorizonDuals:
    """The hover bound's dual of long episodes (σ = 0 for fixed links): the best constant
    price (bisection within a factor 1.5 of the steady-state price of ``links`` (B, J)) and
    the multipliers ``short`` (B, T0, I) of :func:`varying_multipliers` on T0 <= T slots
    grafted onto T by :func:`graft` about that price, both evaluated exactly."""
    sc = scenario
    slots = sc.episode_slots
    mu = np.array([stationary_dual(p, 1.0).price for p in links]) / slots
    sched = bound.schedules(sc, start_pos, sensors, flying=False)
    const, price = constant_price(sched, a0, sc, mu, steps=steps, age_cap=age_cap, spread=1.5)
    lam = graft(short, slots, price)
    varying, _ = bound_dp.dual(sched, lam, a0, sc.slot, grad=False, age_cap=age_cap)
    return HorizonDuals(constant=const, varying=np.maximum(varying, const), age_cap=age_cap)
