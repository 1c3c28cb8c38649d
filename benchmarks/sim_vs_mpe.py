"""Simulator throughput against PettingZoo MPE ``simple_spread``, agent-steps per second.

At equal agent count N (UAVs for us, agents for MPE; default N = 30 and N = 10), with random
actions drawn before the timed loop, measures in the same run, interleaved round by round:

  * our batched core (``rl.core.SwarmCore``) at B = 1 and B = 256 episodes,
  * our PettingZoo wrapper (``rl.env.parallel_env``, B = 1),
  * MPE ``simple_spread_v3.parallel_env(N=N)`` (package mpe2; N agents, N landmarks, discrete
    actions, 25-step episodes),

each for ``--seconds`` per round; a rate is the median over ``--rounds`` rounds. Our scenario
keeps its J = 100 sensors at every N. Episode resets happen inside the timed loops of both.
Prints each rate and its ratio to MPE's at the same N.

    .venv/bin/python benchmarks/sim_vs_mpe.py [--agents 30 10] [--seconds 1] [--rounds 3]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from functools import partial

import numpy as np

# The same core measurement as env_throughput.py (this folder is on sys.path when run).
from env_throughput import rate_core  # noqa: E402

from mfg.runs.machine import with_load
from mfg.system.scenario import Scenario
from rl.env import parallel_env


def rate_parallel_env(env, actions: list[dict], seconds: float) -> float:
    """Agent-steps/s of any PettingZoo ParallelEnv under pre-drawn joint actions."""
    env.reset(seed=0)
    n = len(env.possible_agents)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        env.step(actions[steps % len(actions)])
        if not env.agents:
            env.reset()
        steps += 1
    return steps * n / (time.perf_counter() - start)


def ours_wrapper(sc: Scenario):
    env = parallel_env(sc)
    rng = np.random.default_rng(1)
    acts = [{a: {"move": np.array([rng.uniform(-math.pi, math.pi), rng.uniform(0, sc.v_max)],
                                  dtype=np.float32),
                 "sensor": int(rng.integers(0, sc.num_sensors))} for a in env.possible_agents}
            for _ in range(8)]
    return env, acts


def mpe_spread(n: int):
    from mpe2 import simple_spread_v3

    env = simple_spread_v3.parallel_env(N=n, continuous_actions=False)
    env.reset(seed=0)
    acts = []
    for k in range(8):
        for a in env.possible_agents:
            env.action_space(a).seed(100 * k + env.possible_agents.index(a))
        acts.append({a: env.action_space(a).sample() for a in env.possible_agents})
    return env, acts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, nargs="+", default=[30, 10], help="agent counts N")
    ap.add_argument("--seconds", type=float, default=1.0, help="time per measurement")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds (median)")
    args = ap.parse_args()
    for n in args.agents:
        sc = Scenario(num_uavs=n, num_sensors=100)
        ours_env, ours_acts = ours_wrapper(sc)
        mpe_env, mpe_acts = mpe_spread(n)
        contenders = {
            "MPE simple_spread (PettingZoo parallel)": partial(rate_parallel_env, mpe_env,
                                                               mpe_acts, args.seconds),
            "ours: batched core, B = 1": partial(rate_core, 1, args.seconds, sc),
            "ours: batched core, B = 256": partial(rate_core, 256, args.seconds, sc),
            "ours: PettingZoo wrapper (B = 1)": partial(rate_parallel_env, ours_env, ours_acts,
                                                        args.seconds),
        }
        rates: dict[str, list[float]] = {k: [] for k in contenders}
        for _ in range(args.rounds):
            for name, measure in contenders.items():
                rates[name].append(measure())
        med = {k: statistics.median(v) for k, v in rates.items()}
        base = med["MPE simple_spread (PettingZoo parallel)"]
        print(f"N = {n} agents (ours: J = {sc.num_sensors} sensors; MPE: {n} landmarks);"
              f" agent-steps per second, median of {args.rounds} rounds")
        for name, rate in med.items():
            spread = f"[{min(rates[name]):,.0f} .. {max(rates[name]):,.0f}]"
            print(with_load(f"  {name:40s} {rate:14,.0f}  x{rate / base:9.1f} vs MPE   {spread}"))
        print(flush=True)


if __name__ == "__main__":
    main()
