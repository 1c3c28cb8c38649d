"""Issue 21's heuristic targets on common random numbers: the max-weight assignment
(``matching``) against greedy, hovering at the paper's scale and flying from a central depot,
each also as a ratio to the relaxation floor of the same episodes (rl.floor).

    python benchmarks/matching_targets.py                 # every scenario below
    python benchmarks/matching_targets.py paper depot     # some of them

Prints, per scenario: the floor, greedy and matching at each speed fraction (mean ± 95% CI,
ratio to the floor), the paired difference matching - greedy with its 95% CI, and a verdict
for the targets; the machine's load average beside the timings.
"""

from __future__ import annotations

import argparse
import time

from compare.stats import mean_ci95
from mfg.runs.config import from_mapping
from mfg.runs.machine import load_text, with_load
from mfg.system.scenario import Scenario
from rl.evaluate import evaluate
from rl.floor import relaxation_floor
from rl.heuristics import HeuristicConfig
from rl.methods import make_heuristic

SCENARIOS = {  # name: (settings, matching speed fractions, the target's fraction or None)
    "paper": ({"num_uavs": 20, "num_sensors": 100}, (0.0,), 0.0),
    "uavs30": ({"num_uavs": 30, "num_sensors": 100}, (0.0,), None),
    "uavs10": ({"num_uavs": 10, "num_sensors": 100}, (0.0,), None),
    "uavs5": ({"num_uavs": 5, "num_sensors": 100}, (0.0,), None),
    "sensors400": ({"num_uavs": 20, "num_sensors": 400}, (0.0,), None),
    "depot": ({"num_uavs": 20, "num_sensors": 100, "uav_start": "depot"}, (0.0, 0.3), 0.3),
    "field2500": ({"num_uavs": 20, "num_sensors": 100, "area": 2500.0}, (0.0, 0.15), None),
}
EPISODES, SEED = 100, 0


def run(name: str) -> None:
    settings, fracs, target = SCENARIOS[name]
    sc = from_mapping(Scenario, settings)
    floor = relaxation_floor(sc, EPISODES, SEED).mean
    t0 = time.perf_counter()
    greedy = evaluate(make_heuristic("greedy"), sc, EPISODES, SEED)
    print(f"\n{name} {settings}: floor {floor:.3f} s")
    print(f"  greedy             {greedy.mean:.3f} ± {greedy.ci95:.3f} s"
          f"  ({greedy.mean / floor:.3f}x floor, {time.perf_counter() - t0:.1f} s)")
    for frac in fracs:
        t0 = time.perf_counter()
        pol = make_heuristic("matching", HeuristicConfig(matching_speed_frac=frac))
        res = evaluate(pol, sc, EPISODES, SEED)
        secs = time.perf_counter() - t0
        diff, half = mean_ci95(res.avg_aoi - greedy.avg_aoi)
        print(f"  matching {frac:4.2f} v_max {res.mean:.3f} ± {res.ci95:.3f} s"
              f"  ({res.mean / floor:.3f}x floor, {secs:.1f} s);"
              f" - greedy {diff:+.3f} ± {half:.3f} s ({res.mean / greedy.mean:.3f}x)")
        if target is not None and frac == target:
            verdict = "met" if diff + half < 0 else "MISSED"
            print(with_load(f"  target: matching at {frac} v_max below greedy: {verdict}"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                    help=f"any of {', '.join(SCENARIOS)} (default: all)")
    args = ap.parse_args()
    unknown = sorted(set(args.scenarios) - set(SCENARIOS))
    if unknown:
        ap.error(f"unknown scenario {', '.join(unknown)}: expected any of {', '.join(SCENARIOS)}")
    args.scenarios = args.scenarios or list(SCENARIOS)
    print(f"{EPISODES} evaluation episodes of seed {SEED}, {load_text()}")
    for name in args.scenarios:
        run(name)


if __name__ == "__main__":
    main()
