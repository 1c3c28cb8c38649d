"""One hovering UAV over a long horizon against Kadota et al.'s L_B (issue 33's target: the
hover bound within 1% above L_B = [(sum_j sqrt(1/p_j))^2 + J]/(2J), or above it and below
Max-Weight), printed with the machine's load (docs/model.md §4c, "Long horizons").

    .venv/bin/python benchmarks/bound_long_horizon.py                     # T = 2000, 5000, 20000
    .venv/bin/python benchmarks/bound_long_horizon.py --slots 2000 50000 --episodes 2
    .venv/bin/python benchmarks/bound_long_horizon.py --corner    # the corner target only

J = 20 sensors on the default field, one UAV hovering at its (uniform) start, σ = 0, every age
from 0, seed 0. Per episode and horizon T: L_B; its finite-horizon form from ages 0, L_B(T)
(rl.bound_long.kadota_lb_finite, which every policy obeys); the steady-state relaxation D∞
(the bound's T → ∞ limit); the certified hover dual with one price for all slots and with
time-varying multipliers (optimised on --short-slots slots, grafted onto T); and Max-Weight's
score on the same episode. The duals use the age cap --age-cap (a relaxation; the 2000-slot
row with cap 1000 shows it does not bind).

``--corner``: issue 33's other long-horizon target, one UAV hovering near a corner depot
(benchmarks/weight_suite.py's ``corner1-long``: depot (0.1 L, 0.1 L), std 10 m, J = 100,
2000 slots from ages 0, 20 episodes): the default ``matching`` against Kadota's Max-Weight
(benchmarks/bound_targets.py's own implementation), paired on the same episodes.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from mfg.runs.config import from_mapping
from mfg.runs.machine import load_text, with_load
from mfg.system.scenario import Scenario
from rl import bound_long, exact
from rl.evaluate import evaluate
from rl.floor import Replay, floor_of
from rl.heuristics import HeuristicConfig
from rl.methods import make_heuristic

J = 20
CORNER_LONG = {"num_uavs": 1, "uav_start": "depot", "depot_x": 0.1, "depot_y": 0.1,
               "depot_std": 10.0, "episode_slots": 2000, "initial_aoi_max": 0.0}


def corner(episodes: int) -> None:
    """The default matching against Kadota's Max-Weight near a corner (module docstring)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bound_targets import MaxWeight

    from compare.stats import mean_ci95
    from rl.indices import DEFAULT_WEIGHT

    sc = from_mapping(Scenario, CORNER_LONG)
    t0 = time.perf_counter()
    ours = evaluate(make_heuristic("matching", HeuristicConfig()), sc, episodes, 0)
    mw = evaluate(MaxWeight(), sc, episodes, 0)
    d, h = mean_ci95(ours.avg_aoi - mw.avg_aoi)
    print(f"one UAV near a corner {CORNER_LONG}, {episodes} episodes:"
          f" matching ({DEFAULT_WEIGHT}) {ours.mean:.3f} ± {ours.ci95:.3f} s, Max-Weight"
          f" {mw.mean:.3f} ± {mw.ci95:.3f} s, difference {100 * d / mw.mean:+.2f}% ±"
          f" {100 * h / mw.mean:.2f}% (target within 5%: {abs(d) + h <= 0.05 * mw.mean};"
          f" {time.perf_counter() - t0:.0f} s)")
    print(with_load("done"))


def scenario(slots: int) -> Scenario:
    return from_mapping(Scenario, {"num_uavs": 1, "num_sensors": J, "episode_slots": slots,
                                   "initial_aoi_max": 0.0, "sigma": 0.0})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--slots", type=int, nargs="+", default=[2000, 5000, 20000])
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--short-slots", type=int, default=2000)
    ap.add_argument("--iterations", type=int, default=60, help="L-BFGS steps on the short one")
    ap.add_argument("--age-cap", type=int, default=500)
    ap.add_argument("--corner", action="store_true", help="the corner target only")
    args = ap.parse_args()
    if args.corner:
        return corner(20)
    if args.episodes < 1 or min(args.slots) < args.short_slots or args.age_cap < 1:
        ap.error("--episodes >= 1, --slots >= --short-slots and --age-cap >= 1 are required")
    print(f"one hovering UAV, J = {J}, ages from 0, sigma 0, seed 0; {load_text()}")
    t0 = time.perf_counter()
    short_sc = scenario(args.short_slots)
    rep = evaluate(Replay(), short_sc, args.episodes, 0)
    links = np.array([exact.hover_links(short_sc, rep.start_pos[k], rep.sensors)[0]
                      for k in range(args.episodes)])
    short = bound_long.varying_multipliers(short_sc, rep.start_pos, rep.sensors,
                                           rep.initial_aoi, links, iterations=args.iterations,
                                           age_cap=args.age_cap)
    lb = bound_long.kadota_lb(links, short_sc.slot)
    st = np.array([bound_long.stationary_dual(p, short_sc.slot).value for p in links])
    print(f"multipliers on {args.short_slots} slots: {short.evaluations} dual evaluations,"
          f" {time.perf_counter() - t0:.0f} s")
    for k in range(args.episodes):
        print(f"episode {k}: links {links[k].min():.3f}..{links[k].max():.3f}, L_B {lb[k]:.3f} s,"
              f" steady-state relaxation D∞ {st[k]:.3f} s = {st[k] / lb[k]:.4f} L_B")
    mw_rule = make_heuristic("matching", HeuristicConfig(matching_weight="maxweight"))
    met = {}
    for slots in args.slots:
        t1 = time.perf_counter()
        sc = scenario(slots)
        res = evaluate(Replay(), sc, args.episodes, 0)
        assert np.allclose(res.start_pos, rep.start_pos)  # the same episodes at every T
        caps = (args.age_cap, 1000) if slots == args.short_slots else (args.age_cap,)
        duals = {cap: bound_long.horizon_duals(sc, res.start_pos, res.sensors, res.initial_aoi,
                                               links, short.lam, age_cap=cap)
                 for cap in caps}
        hd = duals[args.age_cap]
        floor = floor_of(res.initial_aoi, sc).avg_aoi
        hover = np.maximum(hd.varying, floor)
        lbt = bound_long.kadota_lb_finite(links, slots, sc.slot)
        mw = evaluate(mw_rule, sc, args.episodes, 0)
        print(f"\nT = {slots} ({time.perf_counter() - t1:.0f} s, {load_text()})")
        print("  ep   L_B(T)/L_B  constant/L_B  hover/L_B  hover/L_B(T)  hover/D∞  T(D∞-hover), s"
              "  Max-Weight/L_B")
        for k in range(args.episodes):
            print(f"  {k:2d}   {lbt[k] / lb[k]:10.4f}  {hd.constant[k] / lb[k]:12.4f}"
                  f"  {hover[k] / lb[k]:9.4f}  {hover[k] / lbt[k]:12.4f}  {hover[k] / st[k]:8.4f}"
                  f"  {slots * (st[k] - hover[k]) / sc.slot:14.1f}  {mw.avg_aoi[k] / lb[k]:14.4f}")
        if len(caps) > 1:
            diff = np.abs(duals[1000].varying - hd.varying).max()
            print(f"  age cap 1000 instead of {args.age_cap}: largest change {diff:.2e} s")
        ok = [(lb[k] <= hover[k] <= 1.01 * lb[k]) or (lb[k] <= hover[k] <= mw.avg_aoi[k])
              for k in range(args.episodes)]
        met[slots] = sum(ok)
        print(f"  target (per episode: within 1% above L_B, or above it and below Max-Weight):"
              f" {sum(ok)} of {args.episodes} episodes")
    print(with_load("\ntarget met in every episode at T = " + (", ".join(
        str(t) for t, n in met.items() if n == args.episodes) or "none of these")
        + f"; total {time.perf_counter() - t0:.0f} s"))


if __name__ == "__main__":
    main()
