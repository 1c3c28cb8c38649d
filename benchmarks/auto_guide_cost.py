"""What ``ppo.guide = auto`` (the default) costs at the paper's scale (I = 20, J = 100, 1000 m):
the teacher search's wall time beside the training's per episode, measured in one process, so
the ratio is on the same load; and the peak memory.

    python benchmarks/auto_guide_cost.py                 # 80 training episodes
    python benchmarks/auto_guide_cost.py --episodes 800 --scenario depot

It prints the search's choice and time, the seconds per training episode (the guide the search
chose, from a trainer given that choice, so the search is not counted twice), and the cost of a
run of ``--budget`` episodes with the search against the same run without it. Timings depend on
the machine's load: the script prints the load average beside them.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from learner_targets import SCENARIOS  # noqa: E402

from mfg.runs.machine import with_load  # noqa: E402
from rl.auto_guide import settle_guide, teacher_folder  # noqa: E402
from rl.mfhppo import PPOTrainer  # noqa: E402
from rl.train_run import resolve_configs  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", choices=SCENARIOS, default="paper")
    ap.add_argument("--episodes", type=int, default=80, help="training episodes timed")
    ap.add_argument("--budget", type=int, default=800, help="the run whose cost is reported")
    args = ap.parse_args()
    torch.set_num_threads(1)
    scenario, cfg = resolve_configs("mfhppo", "default", None,
                                    [f"{k}={v}" for k, v in SCENARIOS[args.scenario].items()])
    with teacher_folder(cfg) as folder:  # an equilibrium solved here: removed after loading
        t0 = time.perf_counter()
        settled, found = settle_guide(scenario, cfg, scenario.seed, folder)
        search_s = time.perf_counter() - t0
        print(with_load(f"{args.scenario}: search {search_s:.2f} s, chose {found.choice}"
                        f" ({found.settings})"), flush=True)
        t0 = time.perf_counter()
        trainer = PPOTrainer(scenario, settled, scenario.seed)  # the warm start's cloning counts
    while trainer.episodes_done < args.episodes:
        trainer.iterate()
    train_s = time.perf_counter() - t0
    per_episode = train_s / trainer.episodes_done
    run_s = per_episode * args.budget
    peak_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    print(with_load(f"training {per_episode:.3f} s per episode ({trainer.episodes_done}"
                    f" episodes); a {args.budget}-episode run: {run_s:.0f} s + the search"
                    f" {search_s:.1f} s = {(run_s + search_s) / run_s:.4f} x; peak memory"
                    f" {peak_gb:.2f} GB"))


if __name__ == "__main__":
    main()
