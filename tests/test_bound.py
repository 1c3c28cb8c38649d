"""The Lagrangian lower bound (rl/bound.py, rl/bound_dp.py) against an independent LP, the
exact optimum of tiny instances (rl/exact.py) and the simulator's own scores."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from scipy.optimize import linprog

from mfg.system.scenario import Scenario
from rl import bound, bound_dp, exact
from rl.evaluate import evaluate
from rl.heuristics import Announce, Greedy, Matching


def _one_sensor_schedule(link: np.ndarray, candidates: int) -> bound_dp.Schedule:
    """A schedule of one episode and one sensor with per-slot links (T, I), sorted by the
    first slot's links (the schedule's contract: one order for every slot)."""
    order = np.argsort(-link[0], kind="stable")
    ranked = link[:, order]
    m = min(candidates, link.shape[1])
    tail = ranked[:, m:]
    return bound_dp.Schedule(
        cand=np.ascontiguousarray(np.broadcast_to(order[:m], (1, 1, len(link), m))),
        clink=np.ascontiguousarray(ranked[None, None, :, :m]),
        tail_len=tail.sum(axis=1)[None, None],
        tail_link=(tail[:, 0] if tail.shape[1] else np.zeros(len(link)))[None, None])


def _brute_sensor(link: np.ndarray, lam: np.ndarray, a0: float, dt: float, n_sensor: int
                  ) -> float:
    """One sensor's value by brute force: each state's r on a grid, each c(r) = min lam . y
    over link . y >= r, 0 <= y <= 1 by enumerating the LP's vertices (a set of UAVs bought
    whole and at most one bought in part), and checked against scipy's linprog."""
    slots, n_uav = lam.shape
    w = 1.0 / (n_sensor * slots)
    grid = np.linspace(0.0, 1.0, 2001)

    def price(t: int) -> np.ndarray:
        best = np.full(grid.shape, np.inf)
        for whole in itertools.product((0, 1), repeat=n_uav):
            y = np.array(whole, dtype=float)
            got, paid = link[t] @ y, lam[t] @ y
            best = np.where(grid <= got, np.minimum(best, paid), best)
            for f in np.flatnonzero(y == 0):  # and one UAV in part
                part = (grid - got) / link[t, f]
                ok = (part > 0) & (part <= 1)
                best = np.where(ok, np.minimum(best, paid + lam[t, f] * part), best)
        return best

    costs = [price(t) for t in range(slots)]
    for t, r in ((0, 0.37), (slots - 1, 0.81)):  # the enumeration is the LP's optimum
        lp = linprog(lam[t], A_ub=-link[t][None], b_ub=[-r], bounds=[(0, 1)] * n_uav)
        assert np.interp(r, grid, costs[t]) == pytest.approx(lp.fun, rel=1e-3, abs=1e-9)
    never, fresh = 0.0, np.zeros(slots + 2)
    for t in range(slots - 1, -1, -1):
        c_fresh = dt * w + fresh[1]
        new = fresh.copy()
        for k in range(t + 1):
            stay = (a0 + (t + 1) * dt) * w + never if k == 0 else (k + 1) * dt * w + fresh[k + 1]
            val = np.min(costs[t] + grid * c_fresh + (1 - grid) * stay)
            if k == 0:
                never_new = val
            else:
                new[k] = val
        never, fresh = never_new, new
    return never


def test_the_closed_form_per_state_matches_a_brute_force_grid_of_lps():
    rng = np.random.default_rng(5)
    slots, n_uav, dt = 4, 3, 1.0
    link = np.sort(rng.uniform(0.05, 0.9, (slots, n_uav)), axis=1)[:, ::-1].copy()
    link[:] = link[0]  # one order for every slot
    lam = rng.uniform(0.0, 0.01, (slots, n_uav))
    a0 = 7.0
    sched = _one_sensor_schedule(link, candidates=n_uav)
    value, _ = bound_dp.dual(sched, lam[None], np.array([[a0]]), dt, grad=False)
    dp_value = value[0] + lam.sum()  # the sensor's own value
    brute = _brute_sensor(link, lam, a0, dt, n_sensor=1)
    # the grid can only do worse than the exact minimum over r, and not by much
    assert dp_value <= brute + 1e-12
    assert brute - dp_value < 1e-4 * brute


def test_merging_the_tail_is_a_relaxation():
    rng = np.random.default_rng(1)
    slots, n_uav = 6, 7
    link = np.sort(rng.uniform(0.0, 0.4, n_uav))[::-1] * np.ones((slots, 1))
    lam = rng.uniform(0.0, 0.02, (slots, n_uav))
    a0 = np.array([[12.0]])
    full, _ = bound_dp.dual(_one_sensor_schedule(link, n_uav), lam[None], a0, 1.0)
    for m in (1, 2, 4):
        merged, _ = bound_dp.dual(_one_sensor_schedule(link, m), lam[None], a0, 1.0)
        assert merged[0] <= full[0] + 1e-12


def test_the_gradient_is_the_smoothed_duals_derivative():
    rng = np.random.default_rng(2)
    sc = Scenario(num_uavs=3, num_sensors=5, episode_slots=6, sigma=0.0)
    pos = rng.uniform(0, sc.area, (2, 3, 2))
    sensors = rng.uniform(0, sc.area, (5, 2))
    sched = bound.schedules(sc, pos, sensors, flying=False)
    a0 = rng.uniform(0, 40, (2, 5))
    lam = rng.uniform(0.001, 0.05, (2, 6, 3))
    tau = 0.01
    _, g = bound_dp.dual(sched, lam, a0, sc.slot, tau=tau)
    h = 1e-7
    for idx in [(0, 0, 0), (1, 3, 2), (0, 5, 1)]:
        up, down = lam.copy(), lam.copy()
        up[idx] += h
        down[idx] -= h
        fd = (bound_dp.dual(sched, up, a0, sc.slot, tau=tau)[0][idx[0]]
              - bound_dp.dual(sched, down, a0, sc.slot, tau=tau)[0][idx[0]]) / (2 * h)
        assert g[idx] == pytest.approx(fd, abs=1e-5)


def test_exact_dp_on_cases_by_hand():
    assert exact.solve(np.ones((1, 1)), np.array([5.0]), 2, 1.0) == pytest.approx(1.0)
    assert exact.solve(np.zeros((1, 1)), np.array([5.0]), 2, 1.0) == pytest.approx(6.5)
    # one sure link on sensor 0 of two: ages (1, 4) then (1, 5)
    assert exact.solve(np.array([[1.0, 0.0]]), np.array([5.0, 3.0]), 2, 1.0) == \
        pytest.approx((2.5 + 3.0) / 2)


def _tiny(seed: int) -> tuple[Scenario, object]:
    rng = np.random.default_rng(seed)
    sc = Scenario(num_uavs=int(rng.integers(1, 3)), num_sensors=int(rng.integers(2, 5)),
                  episode_slots=int(rng.integers(3, 6)), sigma=0.0, seed=seed,
                  area=float(rng.uniform(600, 1500)))
    return sc, evaluate(Matching(), sc, 6, seed)


@pytest.mark.parametrize("seed", range(4))
def test_bounds_lie_below_the_exact_optimum_below_matching(seed):
    sc, res = _tiny(seed)
    bd = bound.bounds_of(res, sc, budget_s=5)
    rng = np.random.default_rng(seed)
    sched = bound.schedules(sc, res.start_pos, res.sensors, flying=False)
    for k in range(len(res.avg_aoi)):
        p = exact.hover_links(sc, res.start_pos[k], res.sensors)
        a0 = res.initial_aoi[k]
        best = exact.solve(p, a0, sc.episode_slots, sc.slot)
        rule = exact.solve(p, a0, sc.episode_slots, sc.slot,
                           exact.policy_chooser(Matching(), sc, res.start_pos[k], res.sensors))
        assert bd.floor[k] <= bd.bound[k] <= bd.hover_bound[k] <= best + 1e-9 <= rule + 2e-9
        # any multipliers give a valid bound
        for _ in range(3):
            lam = rng.exponential(0.05, (1, sc.episode_slots, sc.num_uavs))
            v, _ = bound_dp.dual(bound_dp.Schedule(*(np.asarray(a)[k:k + 1] for a in (
                sched.cand, sched.clink, sched.tail_len, sched.tail_link))), lam,
                a0[None], sc.slot, grad=False)
            assert v[0] <= best + 1e-9


def test_the_exact_value_of_matching_is_what_the_simulator_scores():
    sc = Scenario(num_uavs=2, num_sensors=3, episode_slots=4, sigma=0.0, seed=3)
    res = evaluate(Matching(), sc, 200, 3)
    values = [exact.solve(exact.hover_links(sc, res.start_pos[k], res.sensors),
                          res.initial_aoi[k], sc.episode_slots, sc.slot,
                          exact.policy_chooser(Matching(), sc, res.start_pos[k], res.sensors))
              for k in range(len(res.avg_aoi))]
    diff = res.avg_aoi - np.array(values)  # per episode: score less its own expectation
    assert abs(diff.mean()) < 3 * diff.std(ddof=1) / np.sqrt(len(diff))


@pytest.mark.parametrize("seed", range(3))
def test_floor_bound_hover_bound_and_every_hovering_rule_in_order(seed):
    rng = np.random.default_rng(100 + seed)
    sc = Scenario(num_uavs=int(rng.integers(1, 5)), num_sensors=int(rng.integers(5, 20)),
                  episode_slots=int(rng.integers(5, 15)), sigma=float(rng.uniform(0, 2)),
                  area=float(rng.uniform(500, 2500)), seed=seed,
                  uav_start=str(rng.choice(["uniform", "depot"])))
    bd = bound.evaluation_bounds(sc, 16, seed, budget_s=5)
    assert np.all(bd.floor <= bd.bound) and np.all(bd.bound <= bd.hover_bound)
    for policy, hovers in ((Matching(), True), (Announce(), True), (Greedy(), False)):
        res = evaluate(policy, sc, 16, seed)
        top = bd.hover_bound if hovers else bd.bound
        # the bounds hold in expectation: the mean score within its 95% CI at least
        assert top.mean() <= res.mean + res.ci95, policy.name


def test_summary_json_reports_the_bounds(tmp_path):
    from rl.cli import main

    out = tmp_path / "matching"
    assert main(["--algo", "matching", "--out", str(out), "--set", "num_uavs=2",
                 "--set", "num_sensors=6", "--set", "episode_slots=8",
                 "--eval-episodes", "4", "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    sc = Scenario(num_uavs=2, num_sensors=6, episode_slots=8)
    bd = bound.evaluation_bounds(sc, 4, sc.seed)
    assert summary["bound_avg_aoi_mean"] == pytest.approx(bd.bound.mean(), rel=1e-9)
    assert summary["hover_bound_avg_aoi_mean"] == pytest.approx(bd.hover_bound.mean(), rel=1e-9)
    assert summary["ratio_to_bound"] == pytest.approx(summary["avg_aoi_mean"]
                                                      / summary["bound_avg_aoi_mean"])
    assert summary["floor_avg_aoi_mean"] <= summary["bound_avg_aoi_mean"] \
        <= summary["hover_bound_avg_aoi_mean"] <= summary["avg_aoi_mean"]


def test_an_evaluation_too_large_for_the_bound_says_so_in_its_summary():
    from rl.eval_files import lower_bounds

    sc = Scenario(num_uavs=20000, num_sensors=5000)
    assert "num_uavs" in bound.too_large(sc, 2)
    assert bound.too_large(Scenario(), 100) is None
    small = Scenario(num_uavs=2, num_sensors=3, episode_slots=4)
    res = evaluate(Matching(), small, 2, 0)
    fields = lower_bounds(res, sc)  # the small run's arrays, judged at the large scenario
    assert fields["bound_avg_aoi_mean"] is None and "not computed" in fields["bound_note"]
    assert fields["floor_avg_aoi_mean"] > 0
