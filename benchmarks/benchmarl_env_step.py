"""What TorchRL's PettingZoo wrapper costs per step of our env (the BenchMARL task,
rl/benchmarl_task.py), as a ratio against the PettingZoo env itself stepped in the same run, on
the discrete variant at the paper's scale (I = 20, J = 100), one thread.

    python benchmarks/benchmarl_env_step.py [--uavs 20] [--sensors 100] [--steps 80]

Needs the benchmarl extra. Prints the load average beside the times.
"""

from __future__ import annotations

import argparse
import os
import time

import torch

from mfg.runs.machine import with_load
from rl.benchmarl_task import uav_aoi_task
from rl.env import parallel_env


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--uavs", type=int, default=20)
    ap.add_argument("--sensors", type=int, default=100)
    ap.add_argument("--steps", type=int, default=80)
    args = ap.parse_args()
    torch.set_num_threads(1)
    settings = {"num_uavs": args.uavs, "num_sensors": args.sensors}
    wrapped = uav_aoi_task(**settings).get_env_fun(1, False, 0, "cpu")()
    wrapped.rollout(5)  # warm up
    start = time.perf_counter()
    wrapped.rollout(args.steps, break_when_any_done=False)
    torchrl_ms = (time.perf_counter() - start) / args.steps * 1e3
    env = parallel_env(observation="sensor", reward="difference", action="sensor", **settings)
    env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(args.steps):
        if not env.agents:
            env.reset()
        env.step({a: 0 for a in env.agents})
    own_ms = (time.perf_counter() - start) / args.steps * 1e3
    print(f"I = {args.uavs}, J = {args.sensors}, {args.steps} steps, one thread,"
          f" load {os.getloadavg()[0]:.2f}")
    print(with_load(f"TorchRL PettingZooWrapper: {torchrl_ms:.1f} ms/step; our PettingZoo env:"
                    f" {own_ms:.2f} ms/step; wrapper / env: {torchrl_ms / own_ms:.1f}x"))


if __name__ == "__main__":
    main()
