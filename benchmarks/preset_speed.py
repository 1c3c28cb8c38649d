"""Seconds per training episode of two MF-HPPO presets measured in the same run (one torch
thread), and their ratio: by default Table II's numbers on the sensor-centric network
(``paper``) against the same numbers on the paper's literal per-agent design
(``paper-literal``, the baseline), at the paper's scale (I = 20, J = 100).

    python benchmarks/preset_speed.py                       # paper vs paper-literal
    python benchmarks/preset_speed.py --presets default literal --episodes 32

Each preset runs one warm-up iteration, then whole iterations until ``--episodes`` episodes.
The machine's load average is printed beside the times.
"""

from __future__ import annotations

import argparse
import os
import time

import torch

from mfg.runs.machine import with_load
from mfg.system.scenario import Scenario
from rl.mfhppo import PPOTrainer
from rl.train_config import PPO_ALGOS, PPOConfig, resolve


def seconds_per_episode(scenario: Scenario, preset: str, episodes: int) -> float:
    cfg = resolve(PPOConfig, preset, PPO_ALGOS["mfhppo"], {})
    trainer = PPOTrainer(scenario, cfg, seed=0)
    trainer.iterate()  # warm-up
    iterations = max(1, episodes // cfg.num_envs)
    t0 = time.perf_counter()
    for _ in range(iterations):
        trainer.iterate()
    return (time.perf_counter() - t0) / (iterations * cfg.num_envs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--presets", nargs=2, default=("paper", "paper-literal"),
                    metavar=("PRESET", "BASELINE"))
    ap.add_argument("--episodes", type=int, default=4, help="timed episodes per preset")
    ap.add_argument("--uavs", type=int, default=20)
    ap.add_argument("--sensors", type=int, default=100)
    args = ap.parse_args()
    torch.set_num_threads(1)
    sc = Scenario(num_uavs=args.uavs, num_sensors=args.sensors)
    ours, base = (seconds_per_episode(sc, p, args.episodes) for p in args.presets)
    print(f"I = {sc.num_uavs}, J = {sc.num_sensors}; load {os.getloadavg()[0]:.2f}")
    print(f"{args.presets[0]}: {ours:.3f} s/episode")
    print(f"{args.presets[1]} (baseline): {base:.3f} s/episode")
    print(with_load(f"speed-up: {base / ours:.1f}x"))


if __name__ == "__main__":
    main()
