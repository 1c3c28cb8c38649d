"""The targets of the lower bound (rl/bound.py, issue 33), printed with the machine's load.

    .venv/bin/python benchmarks/bound_targets.py [--episodes 100] [--quick]
    .venv/bin/python benchmarks/bound_targets.py --timing-only     # target 4: the bound's time

1. floor <= bound <= hover bound <= every hovering policy's score on the same episodes, and
   bound, hover bound <= the exact optimum of tiny instances (rl/exact.py);
2. one hovering UAV over a long horizon (ages from 0): the hover bound against Kadota et al.'s
   L_B = [(sum_j sqrt(1 / p_j))^2 + J] / (2 J) slots and Max-Weight's score, with one price
   for all slots (benchmarks/bound_long_horizon.py: time-varying multipliers, longer
   horizons, the finite-horizon L_B and the steady state);
3. the default layout, 40 slots: hover bound / floor at I = 1, 5 (target >= 1.02) and the
   default `matching` / hover bound at I = 1, 5, 10, 20, 30 (target <= 1.05);
4. both bounds for the default scenario's evaluation episodes, seconds (target <= 20 s).
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from mfg.runs.machine import load_text, with_load
from mfg.system.scenario import Scenario
from rl import bound, bound_dp, exact
from rl.core import SwarmCore
from rl.evaluate import evaluate
from rl.heuristics import Announce, Greedy, Matching


def load() -> str:
    """The machine's load averages and CPUs, for every number printed."""
    return load_text()


class MaxWeight:
    """Kadota et al.'s Max-Weight for hovering UAVs, one slot: UAV i polls argmax_j
    p_ij h_j (h_j + 2), h the age in slots (a UAV after the first takes the others' picks'
    residual ages, as rl.heuristics.max_weight_schedule does)."""

    name = "maxweight"

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        pass

    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        h = core.residual_age() / core.scenario.slot
        p = core.scenario.poll_capacity * core.p_link(core.distances())
        rows = np.arange(core.batch_size)
        sensor = np.empty((core.batch_size, core.num_uavs), dtype=np.int64)
        for i in range(core.num_uavs):
            j = (p[:, i] * h * (h + 2)).argmax(axis=1)
            sensor[:, i] = j
            h[rows, j] *= 1.0 - p[rows, i, j]
        zero = np.zeros(sensor.shape)
        return zero, zero, sensor


def ordering(episodes: int) -> None:
    print("\n1. floor <= bound <= hover bound <= scores (default layout, 40 slots, I = 5)")
    sc = Scenario(num_uavs=5)
    bd = bound.evaluation_bounds(sc, episodes, 0)
    print(f"   floor {bd.floor.mean():.3f}  bound {bd.bound.mean():.3f}  hover bound"
          f" {bd.hover_bound.mean():.3f} s ({episodes} episodes, {bd.seconds:.1f} s, {load()})")
    ok = np.all(bd.floor <= bd.bound) and np.all(bd.bound <= bd.hover_bound)
    for policy, hovers in ((Matching(), True), (Announce(), True), (MaxWeight(), True),
                           (Greedy(), False)):
        res = evaluate(policy, sc, episodes, 0)
        top = (bd.hover_bound if hovers else bd.bound).mean()
        ok &= top <= res.mean + res.ci95
        print(f"   {policy.name:10s} {res.mean:.3f} ± {res.ci95:.3f} s = {res.mean / top:.3f}x"
              f" the {'hover ' if hovers else ''}bound")
    print("   tiny instances (I <= 2, J <= 4, 3-5 slots, sigma 0): bound, hover bound, exact")
    for seed in range(4):
        rng = np.random.default_rng(seed)
        tiny = Scenario(num_uavs=int(rng.integers(1, 3)), num_sensors=int(rng.integers(2, 5)),
                        episode_slots=int(rng.integers(3, 6)), sigma=0.0, seed=seed)
        res = evaluate(Matching(), tiny, 4, seed)
        tb = bound.bounds_of(res, tiny)
        best = np.array([exact.solve(exact.hover_links(tiny, res.start_pos[k], res.sensors),
                                     res.initial_aoi[k], tiny.episode_slots, tiny.slot)
                         for k in range(4)])
        ok &= bool(np.all(tb.hover_bound <= best + 1e-9))
        print(f"   I={tiny.num_uavs} J={tiny.num_sensors} T={tiny.episode_slots}:"
              f" {tb.bound.mean():.3f} <= {tb.hover_bound.mean():.3f} <= {best.mean():.3f}")
    print(with_load(f"   ordering holds: {bool(ok)}"))


def constant_price(sched: bound_dp.Schedule, a0: np.ndarray, sc: Scenario, guess: np.ndarray,
                   steps: int = 14) -> np.ndarray:
    """(B,) the best exact dual over multipliers constant in time (one UAV), by bisection
    on the derivative's sign in log price within [guess / 4, 4 guess]; every point valid."""
    lo, hi = np.log(guess / 4), np.log(guess * 4)
    best = np.full(len(guess), -np.inf)
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        lam = np.broadcast_to(np.exp(mid)[:, None, None], (len(guess), sc.episode_slots, 1))
        v, g = bound_dp.dual(sched, lam, a0, sc.slot)
        best = np.maximum(best, v)
        up = g.sum(axis=(1, 2)) > 0
        lo, hi = np.where(up, mid, lo), np.where(up, hi, mid)
    return best


def kadota(slots: int, episodes: int) -> None:
    print(f"\n2. one hovering UAV, {slots} slots, ages from 0 (J = 20, default field, sigma 0)")
    sc = Scenario(num_uavs=1, num_sensors=20, episode_slots=slots, initial_aoi_max=0.0,
                  sigma=0.0)
    start = time.perf_counter()
    mw = evaluate(MaxWeight(), sc, episodes, 0)
    p = np.array([exact.hover_links(sc, mw.start_pos[k], mw.sensors)[0]
                  for k in range(episodes)])  # (K, J)
    j = sc.num_sensors
    lb = sc.slot * ((np.sqrt(1 / p).sum(axis=1)) ** 2 + j) / (2 * j)
    # the steady-state price: sqrt(mu) = sum_j sqrt(dt / (2 J p_j)), per slot mu / T
    guess = (np.sqrt(sc.slot / (2 * j * p)).sum(axis=1)) ** 2 / slots
    sched = bound.schedules(sc, mw.start_pos, mw.sensors, flying=False)
    hb = np.maximum(constant_price(sched, mw.initial_aoi, sc, guess),
                    bound.floor_of(mw.initial_aoi, sc).avg_aoi)
    print(f"   L_B {lb.mean():.3f}  hover bound {hb.mean():.3f} ({hb.mean() / lb.mean():.4f}x"
          f" L_B)  Max-Weight {mw.mean:.3f} ± {mw.ci95:.3f} s ({episodes} episodes,"
          f" {time.perf_counter() - start:.0f} s, {load()})")
    for k in range(episodes):
        print(f"   episode {k}: links {p[k].min():.3f}..{p[k].max():.3f}  L_B {lb[k]:.3f}"
              f"  hover bound {hb[k]:.3f} ({hb[k] / lb[k]:.4f}x)  Max-Weight {mw.avg_aoi[k]:.3f}")
    within = hb.mean() <= 1.01 * lb.mean() and hb.mean() >= lb.mean()
    print(with_load("   target (within 1% above L_B, or above it and below Max-Weight): "
                    f"{within or lb.mean() <= hb.mean() <= mw.mean}"))


def default_layout(episodes: int, sizes: tuple[int, ...]) -> None:
    print(f"\n3. default layout, 40 slots, {episodes} episodes: hover bound / floor and"
          " matching / hover bound")
    for n in sizes:
        sc = Scenario(num_uavs=n)
        bd = bound.evaluation_bounds(sc, episodes, 0)
        res = evaluate(Matching(), sc, episodes, 0)
        fl, hb = bd.floor.mean(), bd.hover_bound.mean()
        print(f"   I = {n:2d}: floor {fl:.3f}  bound {bd.bound.mean():.3f}  hover bound {hb:.3f}"
              f" ({hb / fl:.3f}x floor; dual {bd.hover_dual.mean() / fl:.3f}x)  matching"
              f" {res.mean:.3f} ({res.mean / hb:.3f}x hover bound)  [{bd.seconds:.0f} s,"
              f" {load()}]")


def timing(episodes: int) -> None:
    print(f"\n4. both bounds, default scenario (I = 30, J = 100), {episodes} episodes")
    bound.evaluation_bounds(Scenario(num_uavs=2, num_sensors=3, episode_slots=3), 2, 0)
    before, cpu = load(), time.process_time()
    bd = bound.evaluation_bounds(Scenario(), episodes, 0)
    cpu = time.process_time() - cpu  # this process's CPU time: what the load does not inflate
    print(f"   {bd.seconds:.1f} s wall, {cpu:.1f} s CPU (target <= 20 s; {before} before,"
          f" {load()} after);"
          f" floor {bd.floor.mean():.3f}, bound {bd.bound.mean():.3f}, hover bound"
          f" {bd.hover_bound.mean():.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=100, help="episodes of targets 1 and 3")
    ap.add_argument("--timing-episodes", type=int, default=100)
    ap.add_argument("--long-episodes", type=int, default=3, help="episodes of target 2")
    ap.add_argument("--slots", type=int, default=2000, help="long-horizon slots (target 2)")
    ap.add_argument("--quick", action="store_true", help="fewer episodes and sizes")
    ap.add_argument("--timing-only", action="store_true", help="target 4 only")
    args = ap.parse_args()
    eps = 16 if args.quick else args.episodes
    print(f"bound targets: {platform.machine()}, Python {platform.python_version()}, {load()}")
    timing(16 if args.quick else args.timing_episodes)
    if args.timing_only:
        return
    ordering(eps)
    kadota(400 if args.quick else args.slots, args.long_episodes)
    default_layout(eps, (1, 5) if args.quick else (1, 5, 10, 20, 30))


if __name__ == "__main__":
    main()
