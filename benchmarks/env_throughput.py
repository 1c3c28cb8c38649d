"""Simulator throughput, agent-steps per second, for I = 30 UAVs and J = 100 sensors.

Measures the batched core at B = 1 and B = 256, the PettingZoo wrapper, and a baseline measured
in the same run: the same slot written as a plain Python loop over agents (how simulators are
commonly written). Prints each rate, its ratio to the baseline, and the issue's targets.

    .venv/bin/python benchmarks/env_throughput.py [--seconds 2]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from mfg.runs.machine import with_load
from mfg.system.scenario import Scenario
from rl.core import SwarmCore, reflect
from rl.env import parallel_env

SCENARIO = Scenario(num_uavs=30, num_sensors=100)


def rate_core(batch: int, seconds: float, scenario: Scenario = SCENARIO) -> float:
    """Agent-steps/s of the batched core with B = ``batch`` (also used by sim_vs_mpe.py)."""
    core = SwarmCore(scenario, batch)
    rng = np.random.default_rng(0)
    core.reset(rng)
    n = scenario.num_uavs
    # Pre-drawn actions: measure the simulator, not the action sampling.
    acts = [(rng.uniform(-math.pi, math.pi, (batch, n)), rng.uniform(0, scenario.v_max, (batch, n)),
             rng.integers(0, scenario.num_sensors, (batch, n))) for _ in range(8)]
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        if core.step(*acts[steps % 8]).done:
            core.reset(rng)
        steps += 1
    return steps * batch * n / (time.perf_counter() - start)


def rate_wrapper(seconds: float) -> float:
    env = parallel_env(SCENARIO)
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    acts = [{a: {"move": np.array([rng.uniform(-3, 3), rng.uniform(0, 15)], dtype=np.float32),
                 "sensor": int(rng.integers(0, 100))} for a in env.possible_agents}
            for _ in range(8)]
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        _, _, _, trunc, _ = env.step(acts[steps % 8])
        if any(trunc.values()):
            env.reset()
        steps += 1
    return steps * SCENARIO.num_uavs / (time.perf_counter() - start)


def rate_python_loop(seconds: float) -> float:
    """Baseline: the same slot, one agent at a time in Python."""
    sc, core = SCENARIO, SwarmCore(SCENARIO, 1)
    rng = np.random.default_rng(0)
    pos = rng.uniform(0, sc.area, (sc.num_uavs, 2))
    aoi = rng.uniform(0, 40, sc.num_sensors)
    beta = sc.channel.speed_penalty / sc.v_max**2
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        delivered = set()
        for i in range(sc.num_uavs):
            h, s, j = rng.uniform(-3, 3), rng.uniform(0, 15), int(rng.integers(0, 100))
            pos[i] += (s * math.cos(h), s * math.sin(h))
            pos[i] = reflect(pos[i] + rng.standard_normal(2), sc.area)
            d = float(np.hypot(*(pos[i] - core.sensors[j])))
            if rng.random() < core.p_link(d) * (1 - beta * s * s):
                delivered.add(j)
        aoi += sc.slot
        for j in delivered:
            aoi[j] = sc.slot
        steps += 1
    return steps * sc.num_uavs / (time.perf_counter() - start)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="time per measurement")
    args = ap.parse_args()
    base = rate_python_loop(args.seconds)
    rows = [
        ("python loop over agents (baseline)", base, None),
        ("batched core, B = 1", rate_core(1, args.seconds), 300_000),
        ("batched core, B = 256", rate_core(256, args.seconds), 2_000_000),
        ("PettingZoo wrapper (B = 1)", rate_wrapper(args.seconds), None),
    ]
    print(f"I = {SCENARIO.num_uavs}, J = {SCENARIO.num_sensors}; agent-steps per second")
    for name, rate, target in rows:
        goal = "" if target is None else (
            f"  target >= {target:,}: {'met' if rate >= target else 'MISSED'}")
        print(with_load(f"{name:38s} {rate:14,.0f}   x{rate / base:8.1f} vs baseline{goal}"))
    core1 = rows[1][1]
    print(with_load(f"wrapper overhead: the core at B = 1 is {core1 / rows[3][1]:.1f}x the"
                    " wrapper's rate"))


if __name__ == "__main__":
    main()
