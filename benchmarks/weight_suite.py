"""The assignment weights on one suite (docs/model.md, "Assignment weights"): the ``matching``
heuristic with every weight of :data:`rl.indices.WEIGHTS` on the same evaluation episodes
(common random numbers: :func:`rl.evaluate.evaluate` with one seed), the paired difference to
``linear`` (p A, the weight before the indices) with its 95% CI, and the targets of issue 33.

    python benchmarks/weight_suite.py                    # every scenario, 100 episodes
    python benchmarks/weight_suite.py field2500 corner   # some of them
    python benchmarks/weight_suite.py --episodes 20
    python benchmarks/weight_suite.py --rule greedy paper corner   # another assignment rule

Scenarios (J = 100 sensors, uniform layout, 40 slots unless said): ``paper`` I = 20 and
``defaults`` I = 30 hovering; ``uavs1``/``uavs5``/``uavs10``; the 2500 m field at I = 20
hovering and flying at 0.3 v_max (``heuristics.matching_speed_frac``); a depot in a field corner
(I = 20, depot at (0.1 L, 0.1 L), std 50 m) hovering and flying at 0.3 v_max; one hovering UAV
near that corner (std 10 m) over 2000 slots with every age starting at 0 (``corner1-long``:
a steady state, 20 episodes). Prints the mean ± 95% CI of each weight, its paired difference
to linear in % with the CI, the suite's mean change per weight, the targets, and the load.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from compare.stats import mean_ci95
from mfg.runs.config import from_mapping
from mfg.runs.machine import load_text, with_load
from mfg.system.scenario import Scenario
from rl.evaluate import evaluate
from rl.heuristics import HeuristicConfig
from rl.indices import DEFAULT_WEIGHT, WEIGHT_NAMES
from rl.methods import make_heuristic

CORNER = {"uav_start": "depot", "depot_x": 0.1, "depot_y": 0.1, "depot_std": 50.0}
SCENARIOS = {  # name: (scenario settings, matching speed fraction, episodes or None)
    "paper": ({"num_uavs": 20}, 0.0, None),
    "defaults": ({}, 0.0, None),
    "uavs1": ({"num_uavs": 1}, 0.0, None),
    "uavs5": ({"num_uavs": 5}, 0.0, None),
    "uavs10": ({"num_uavs": 10}, 0.0, None),
    "field2500": ({"num_uavs": 20, "area": 2500.0}, 0.0, None),
    "field2500-fly": ({"num_uavs": 20, "area": 2500.0}, 0.3, None),
    "corner": ({"num_uavs": 20, **CORNER}, 0.0, None),
    "corner-fly": ({"num_uavs": 20, **CORNER}, 0.3, None),
    "corner1-long": ({"num_uavs": 1, **CORNER, "depot_std": 10.0, "episode_slots": 2000,
                      "initial_aoi_max": 0.0}, 0.0, 20),
}
UNEQUAL = ("field2500", "field2500-fly", "corner", "corner-fly")  # target: >= 3% below linear
SEED = 0
RULES = ("matching", "greedy", "announce", "circular")  # the heuristics that take the weight


def run(name: str, episodes: int, rule: str = "matching") -> dict[str, float]:
    """Print one scenario's rows; returns each weight's paired change to linear, %."""
    settings, frac, own = SCENARIOS[name]
    sc = from_mapping(Scenario, settings)
    k = own or episodes
    print(f"\n{name} {settings} {rule}" + (f" at {frac} v_max" if rule == "matching" else "")
          + f", {k} episodes")
    res, secs = {}, {}
    for weight in WEIGHT_NAMES:
        t0 = time.perf_counter()
        cfg = HeuristicConfig(matching_speed_frac=frac, matching_weight=weight)
        res[weight] = evaluate(make_heuristic(rule, cfg), sc, k, SEED)
        secs[weight] = time.perf_counter() - t0
    base = res["linear"]
    change = {}
    for weight, r in res.items():
        diff, half = mean_ci95(r.avg_aoi - base.avg_aoi)
        change[weight] = 100.0 * diff / base.mean
        print(f"  {weight:16s} {r.mean:8.4f} ± {r.ci95:.4f} s   - linear {diff:+.4f} ± {half:.4f}"
              f" s ({change[weight]:+6.2f}% ± {100.0 * half / base.mean:.2f}%)"
              f"   {secs[weight]:.1f} s")
    return change


def targets(changes: dict[str, dict[str, float]]) -> None:
    """The issue's targets for the default weight, where the suite ran their scenarios."""
    d = DEFAULT_WEIGHT
    for name in UNEQUAL:
        if name in changes:
            c = changes[name][d]
            print(f"  {name}: {d} {c:+.2f}% vs linear (target <= -3%):"
                  f" {'met' if c <= -3.0 else 'MISSED'}")
    if "paper" in changes:
        c = changes["paper"][d]
        print(f"  paper: {d} {c:+.2f}% vs linear (target within ±0.3%):"
              f" {'met' if abs(c) <= 0.3 else 'MISSED'}")
    if "corner1-long" in changes:
        c = changes["corner1-long"]
        rel = (1 + c[d] / 100) / (1 + c["maxweight"] / 100) - 1
        print(f"  corner1-long: {d} {100 * rel:+.2f}% vs maxweight (target within 5%):"
              f" {'met' if abs(rel) <= 0.05 else 'MISSED'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                    help=f"any of {', '.join(SCENARIOS)} (default: all)")
    ap.add_argument("--episodes", type=int, default=100,
                    help="evaluation episodes per 40-slot scenario (default 100)")
    ap.add_argument("--rule", choices=RULES, default="matching",
                    help="the assignment rule to score (default matching; the flying"
                    " scenarios' speed is matching's)")
    args = ap.parse_args()
    unknown = sorted(set(args.scenarios) - set(SCENARIOS))
    if unknown:
        ap.error(f"unknown scenario {', '.join(unknown)}: expected any of {', '.join(SCENARIOS)}")
    if args.episodes < 2:
        ap.error(f"--episodes = {args.episodes} is out of range: allowed [2, inf]")
    print(f"seed {SEED}, {load_text()}")
    t0 = time.perf_counter()
    changes = {name: run(name, args.episodes, args.rule)
               for name in args.scenarios or SCENARIOS}
    print("\nsuite mean change vs linear (%): " + ", ".join(
        f"{w} {np.mean([c[w] for c in changes.values()]):+.2f}" for w in WEIGHT_NAMES))
    print(f"default (heuristics.matching_weight): {DEFAULT_WEIGHT}")
    if args.rule == "matching":  # the targets are the matching rule's
        targets(changes)
    print(with_load(f"total {time.perf_counter() - t0:.0f} s"))


if __name__ == "__main__":
    main()
