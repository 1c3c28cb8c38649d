"""The announce-and-revise heuristic (issue 10, item 4) against greedy max-weight, at the paper's
scale (I = 20 UAVs, J = 100 sensors, 1000 m, uniform sensors).

Every row is evaluated on the same common-random-number episodes as greedy on its scenario, so
the "minus greedy" column is a paired difference with its 95% CI (per-episode differences).
Rows: 0, 1, 2, 4 revise rounds hovering (uniform start); depot start, 4 rounds hovering and
flying toward the claimed sensor at 0.3 v_max.

``--matching`` prints instead what could take a policy below the one-slot max-weight assignment
at the paper's scale (issue 22's stretch), each row paired against matching hovering: the
assignment flying toward its sensor at a few speed fractions, and the assignment on the
non-myopic index weights of single-link AoI scheduling (p A^k; Kadota et al.'s Whittle index
p A (A + (2 - p) / p) for an unreliable link), which value an old sensor more than p A does.

    .venv/bin/python benchmarks/announce_rounds.py [--episodes 50] [--seed 0]
    .venv/bin/python benchmarks/announce_rounds.py --matching --episodes 100
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.optimize import linear_sum_assignment

from compare.stats import mean_ci95
from mfg.runs.machine import with_load
from mfg.system.scenario import Scenario
from rl.evaluate import evaluate
from rl.heuristics import Announce, HeuristicConfig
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


FRACTIONS = (0.02, 0.05, 0.1, 0.2)
INDEX_WEIGHTS = {  # (B, I, J) assignment weights from links p and residual ages a (B, 1, J)
    "p A^1.5": lambda p, a: p * a**1.5,
    "p A^2": lambda p, a: p * a * a,
    "p A (A + 2)": lambda p, a: p * a * (a + 2.0),
    "Whittle p A (A + (2 - p) / p)": lambda p, a: p * a * (a + (2.0 - p) / p),
}


class IndexMatching:
    """The one-slot assignment (every UAV one sensor, every sensor one UAV) maximising the sum
    of ``weight(p_ij, A_j - S_j)`` instead of p_ij (A_j - S_j); hovering."""

    def __init__(self, name: str, weight) -> None:
        self.name, self.weight = name, weight

    def reset(self, core, rng) -> None:
        pass

    def act(self, core):
        w = self.weight(core.p_link(core.distances()), core.residual_age()[:, None, :])
        sensor = np.empty(w.shape[:2], dtype=np.int64)
        for e in range(w.shape[0]):  # I <= J at the paper's scale: one round
            rows, cols = linear_sum_assignment(w[e], maximize=True)
            sensor[e, rows] = cols
        zero = np.zeros(sensor.shape)
        return zero, zero, sensor


def matching_rows(episodes: int, seed: int) -> None:
    """The rows of ``--matching``: paired against matching hovering on the paper's scale."""
    base = evaluate(make_heuristic("matching"), UNIFORM, episodes, seed)
    print(f"I = 20, J = 100, 1000 m, {episodes} episodes, seed {seed}; matching hovering"
          f" {base.mean:.3f} ± {base.ci95:.3f} s")
    policies = [(f"matching at {f:.2f} v_max",
                 make_heuristic("matching", HeuristicConfig(matching_speed_frac=f)))
                for f in FRACTIONS]
    policies += [(f"assignment on {k}", IndexMatching(k, w)) for k, w in INDEX_WEIGHTS.items()]
    for label, policy in policies:
        res = evaluate(policy, UNIFORM, episodes, seed)
        dm, dh = mean_ci95(res.avg_aoi - base.avg_aoi)
        print(with_load(f"{label:34s} {res.mean:9.3f} ± {res.ci95:5.3f}  minus matching"
                        f" {dm:+.4f} ± {dh:.4f}"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--matching", action="store_true",
                    help="the rows against matching hovering (module doc) instead")
    args = ap.parse_args()
    if args.matching:
        matching_rows(args.episodes, args.seed)
        return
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
