"""The long-horizon tools of the bound: the age cap of rl/bound_dp.py (a relaxation that merges
the states refreshed long ago) and the steady-state relaxation and finite-horizon Kadota bound
of rl/bound_long.py, against independent references."""

from __future__ import annotations

import numpy as np
import pytest

from mfg.system.scenario import Scenario
from rl import bound, bound_dp, bound_long, exact


def _capped_reference(p: float, lam: np.ndarray, a0: float, dt: float, n_sensor: int,
                      cap: int) -> float:
    """One sensor polled by one UAV of link p, a refreshed sensor's age charged
    min(age, cap dt) (the never-refreshed one its own age), by a DP over the true ages (no
    merging): V_t(s) = min over r <= p of lam_t r / p + w c(s') + V_{t+1}(s'), r the refresh
    probability; a state is (refreshed?, age)."""
    slots = len(lam)
    w = 1.0 / (n_sensor * slots)

    def cost(state: tuple[bool, float]) -> float:
        return min(state[1], cap * dt) if state[0] else state[1]

    values: dict[tuple[bool, float], float] = {}  # state entering the next slot -> value
    for t in range(slots - 1, -1, -1):
        states = {(False, a0 + t * dt)} | {(True, k * dt) for k in range(1, t + 1)}
        nxt, values = values, {}
        for s in states:
            grown, fresh = (s[0], s[1] + dt), (True, dt)
            stay = w * cost(grown) + nxt.get(grown, 0.0)
            renew = w * cost(fresh) + nxt.get(fresh, 0.0)
            values[s] = stay - max(0.0, p * (stay - renew) - lam[t])
    return values[(False, a0)]


def _one_uav(link: float, slots: int) -> bound_dp.Schedule:
    z = np.zeros((1, 1, slots))
    return bound_dp.Schedule(cand=np.zeros((1, 1, slots, 1), dtype=np.int64),
                             clink=np.full((1, 1, slots, 1), link), tail_len=z, tail_link=z)


@pytest.mark.parametrize("cap", [1, 2, 5, 9])
def test_the_capped_dp_is_the_dp_of_capped_costs_over_the_true_ages(cap):
    rng = np.random.default_rng(cap)
    slots, link, a0 = 9, 0.4, 3.0
    lam = rng.uniform(0.0, 0.05, slots)
    got, _ = bound_dp.dual(_one_uav(link, slots), lam[None, :, None], np.array([[a0]]), 1.0,
                           age_cap=cap)
    want = _capped_reference(link, lam, a0, 1.0, 1, cap) - lam.sum()
    assert got[0] == pytest.approx(want, abs=1e-12)


def test_an_age_cap_is_exact_from_the_horizon_on_and_a_relaxation_below_it():
    rng = np.random.default_rng(3)
    sc = Scenario(num_uavs=3, num_sensors=6, episode_slots=25, sigma=0.0)
    pos = rng.uniform(0, sc.area, (2, 3, 2))
    sensors = rng.uniform(0, sc.area, (6, 2))
    sched = bound.schedules(sc, pos, sensors, flying=False)
    a0 = rng.uniform(0, 40, (2, 6))
    lam = rng.uniform(0.0, 0.05, (2, 25, 3))
    exact_v, exact_g = bound_dp.dual(sched, lam, a0, sc.slot)
    same_v, same_g = bound_dp.dual(sched, lam, a0, sc.slot, age_cap=25)
    assert np.array_equal(same_v, exact_v) and np.array_equal(same_g, exact_g)
    previous = exact_v
    for cap in (20, 10, 4, 1):  # each lower cap charges less: the dual only falls
        v, _ = bound_dp.dual(sched, lam, a0, sc.slot, age_cap=cap)
        assert np.all(v <= previous + 1e-12)
        previous = v
    with pytest.raises(ValueError, match="age_cap"):
        bound_dp.dual(sched, lam, a0, sc.slot, age_cap=0)


def test_the_capped_gradient_is_the_smoothed_duals_derivative():
    rng = np.random.default_rng(4)
    slots, link = 12, 0.3
    lam = rng.uniform(0.001, 0.05, (1, slots, 1))
    a0 = np.array([[5.0]])
    sched = _one_uav(link, slots)
    _, g = bound_dp.dual(sched, lam, a0, 1.0, tau=0.01, age_cap=4)
    h = 1e-7
    for t in (0, 5, 11):
        up, down = lam.copy(), lam.copy()
        up[0, t, 0] += h
        down[0, t, 0] -= h
        fd = (bound_dp.dual(sched, up, a0, 1.0, tau=0.01, age_cap=4)[0][0]
              - bound_dp.dual(sched, down, a0, 1.0, tau=0.01, age_cap=4)[0][0]) / (2 * h)
        assert g[0, t, 0] == pytest.approx(fd, abs=1e-6)


def test_the_whittle_threshold_is_the_best_threshold_of_the_renewal_cost():
    rng = np.random.default_rng(5)
    h = np.arange(1, 2001, dtype=float)
    for _ in range(20):
        p, price = rng.uniform(0.02, 1.0, 4), rng.uniform(0.0, 400.0)
        grid = bound_long.threshold_cost(p[:, None], h[None, :], price)
        got = bound_long.threshold_cost(p, bound_long.thresholds(p, price), price)
        assert got == pytest.approx(grid.min(axis=1), rel=1e-12)


def test_the_steady_state_relaxation_lies_above_kadotas_lb_and_is_the_long_duals_limit():
    rng = np.random.default_rng(6)
    for _ in range(10):
        p = rng.uniform(0.03, 1.0, 6)
        st = bound_long.stationary_dual(p, 1.0)
        assert st.value >= bound_long.kadota_lb(p, 1.0) - 1e-9
        assert st.value <= bound_long.kadota_lb(p, 1.0) * 1.2
    p = np.array([0.9, 0.5, 0.2])  # one UAV, three sensors, a long episode from ages 0
    st = bound_long.stationary_dual(p, 1.0)
    slots = 3000
    sched = bound_dp.Schedule(
        cand=np.zeros((1, 3, slots, 1), dtype=np.int64),
        clink=np.broadcast_to(p[None, :, None, None], (1, 3, slots, 1)).copy(),
        tail_len=np.zeros((1, 3, slots)), tail_link=np.zeros((1, 3, slots)))
    lam = np.full((1, slots, 1), st.price / slots)
    v, _ = bound_dp.dual(sched, lam, np.zeros((1, 3)), 1.0, grad=False, age_cap=300)
    assert st.value * 0.99 < v[0] < st.value


def test_the_finite_horizon_lb_lies_below_the_exact_optimum_from_ages_zero():
    rng = np.random.default_rng(7)
    for slots in (3, 5, 7):
        p = rng.uniform(0.1, 1.0, (1, 3))
        best = exact.solve(p, np.zeros(3), slots, 1.0)
        assert bound_long.kadota_lb_finite(p[0], slots, 1.0) <= best + 1e-12
    p = np.array([0.3, 0.7])
    assert bound_long.kadota_lb_finite(p, 10 ** 9, 1.0) == pytest.approx(
        bound_long.kadota_lb(p, 1.0), rel=1e-8)
    assert bound_long.kadota_lb(np.ones(4), 1.0) == pytest.approx(2.5)  # round robin: 1..4


def test_this_projects_ages_are_kadotas_round_robin_scores_j_plus_one_over_two():
    """Three sure links from ages 0: the optimum (round robin) scores 1, 5/3, then 2 = (J + 1)/2
    per slot, L_B at p = 1: ages count 1, ..., J after the update, as Kadota et al.'s h."""
    slots = 30
    best = exact.solve(np.ones((1, 3)), np.zeros(3), slots, 1.0)
    assert best == pytest.approx((1.0 + 5.0 / 3.0 + 2.0 * (slots - 2)) / slots)
    assert bound_long.kadota_lb(np.ones(3), 1.0) == pytest.approx(2.0)


def test_grafted_multipliers_keep_the_short_solutions_ends_rescaled():
    short = np.arange(1.0, 7.0).reshape(1, 6, 1)  # six slots: ends 1, 2, 3 and 4, 5, 6
    lam = bound_long.graft(short, 10, np.array([0.5]))
    want = np.concatenate([[1.0, 2.0, 3.0], np.full(4, 0.5 / 0.6), [4.0, 5.0, 6.0]]) * 0.6
    assert lam[0, :, 0] == pytest.approx(want)
