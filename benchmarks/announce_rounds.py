"""The announce-and-revise heuristic (issue 10, item 4) against greedy max-weight, at the paper's
scale (I = 20 UAVs, J = 100 sensors, 1000 m, uniform sensors).

Every row is evaluated on the same common-random-number episodes as greedy on its scenario, so
the "minus greedy" column is a paired difference with its 95% CI (per-episode differences).
Rows: 0, 1, 2, 4 revise rounds hovering (uniform start); depot start, 4 rounds hovering and
flying toward the claimed sensor at 0.3 v_max.

    .venv/bin/python benchmarks/announce_rounds.py [--episodes 50] [--seed 0]
"""

from __future__ import annotations

import argparse
import time

from compare.stats import mean_ci95
from mfg.runs.machine import with_load
from mfg.system.scenario import Scenario
from rl.evaluate import evaluate
from rl.heuristics import Announce
from rl.methods import make_heuristic

UNIFORM = Scenario(num_uavs=20, num_sensors=100, area=1000.0)
DEPOT = Scenario(num_uavs=20, num_sensors=100, area=1000.0, uav_start="depot")
ROWS = [  # (label, scenario name, rounds, speed fraction)
    ("announce-0, hover", "uniform", 0, 0.0),
    ("announce-1, hover", "uniform", 1, 0.0),
    ("announce-2, hover", "uniform", 2, 0.0),
    ("announce-4, hover", "uniform", 4, 0.0),
    ("announce-4, hover", "depot", 4, 0.0),
    ("announce-4, 0.3 v_max", "depot", 4, 0.3),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    scenarios = {"uniform": UNIFORM, "depot": DEPOT}
    greedy = {k: evaluate(make_heuristic("greedy"), sc, args.episodes, args.seed)
              for k, sc in scenarios.items()}
    print(f"I = 20, J = 100, 1000 m, {args.episodes} episodes, seed {args.seed}")
    print(f"{'scenario':8s} {'policy':22s} {'avg AoI, s':>16s} {'minus greedy, s':>18s}"
          f" {'time, s':>8s}")
    for k, g in greedy.items():
        m, h = mean_ci95(g.avg_aoi)
        print(f"{k:8s} {'greedy':22s} {m:9.3f} ± {h:5.3f} {'':>18s}")
    for label, key, rounds, frac in ROWS:
        start = time.perf_counter()
        res = evaluate(Announce(rounds, frac), scenarios[key], args.episodes, args.seed)
        wall = time.perf_counter() - start
        m, h = mean_ci95(res.avg_aoi)
        dm, dh = mean_ci95(res.avg_aoi - greedy[key].avg_aoi)
        print(with_load(f"{key:8s} {label:22s} {m:9.3f} ± {h:5.3f} {dm:+11.3f} ± {dh:5.3f}"
                        f" {wall:8.1f}"))


if __name__ == "__main__":
    main()
