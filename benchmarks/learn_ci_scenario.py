"""How fast a PPO config learns on the CI scenario (I = 4, J = 10, L = 500 m): prints the
training average AoI every 20 iterations, beside RSTD and sequential max-weight (greedy) on
the same evaluation episodes. The learning test's budget (tests/test_rl_train.py) was chosen
from runs like

    python benchmarks/learn_ci_scenario.py --episodes 960
    python benchmarks/learn_ci_scenario.py --set arch=flat --set shared=false --set reward=team
"""

from __future__ import annotations

import argparse
import time

import torch

from mfg.runs.config import from_mapping, parse_overrides
from mfg.system.scenario import Scenario
from rl.evaluate import evaluate
from rl.heuristics import RSTD, Greedy
from rl.mfhppo import PPOTrainer
from rl.train_config import PPOConfig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--set", dest="overrides", action="append", default=[],
                    help="PPOConfig key=value")
    ap.add_argument("--episodes", type=int, default=1600)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    sc = Scenario(num_uavs=4, num_sensors=10, area=500.0, seed=args.seed)
    cfg = from_mapping(PPOConfig, parse_overrides(args.overrides))
    print(f"rstd {evaluate(RSTD(), sc, 64, 123).mean:.3f}"
          f"  greedy {evaluate(Greedy(), sc, 64, 123).mean:.3f}")
    trainer = PPOTrainer(sc, cfg, args.seed)
    t0 = time.perf_counter()
    while trainer.episodes_done < args.episodes:
        row = trainer.iterate()
        if row["iteration"] % 20 == 0:
            print(f"episode {row['episode']:5d}  train avg AoI {row['avg_aoi']:.3f}"
                  f"  approx_kl {row['approx_kl']:.4f}  clip {row['clip_fraction']:.3f}"
                  f"  {time.perf_counter() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main()
