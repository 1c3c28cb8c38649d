"""Shared by benchmarks/massive_sim.py and benchmarks/scaling_figure.py: what a slot of the
simulator costs when a policy flies a large swarm.

- :func:`flow_solution`: a solution file's arrays for a scenario (a steady swirl for v*, so the
  UAVs move and their neighbour lists age, and zero expected ages), enough for the MFG
  controller, whose cost per slot does not depend on what the solver found;
- :func:`policy_for`: the policy a method name flies (``matching``, ``mfg`` the equilibrium's
  controller with the matching rule, ``mfhppo-k16`` MF-HPPO's untrained network with 16
  candidates: its cost per slot is the trained one's);
- :func:`slot_seconds`: wall and CPU seconds per slot of policy plus simulator, over slots
  after a warm-up slot (the lists' first build and the compiles), and for an assignment rule
  the sensors per UAV its neighbour lists held.
"""

from __future__ import annotations

import time

import numpy as np

from mfg.solution_file import SavedSolution
from mfg.system.layouts import scenario_sensors
from mfg.system.scenario import Scenario

METHODS = ("matching", "mfg", "mfhppo-k16")


def flow_solution(sc: Scenario, n: int = 16) -> SavedSolution:
    """A steady swirl of up to ~10 m/s about the field's centre for v*(x, t) on an n x n grid,
    uniform density, zero expected ages, on ``sc``'s sensors."""
    c = (np.arange(n) + 0.5) * sc.area / n
    xx, yy = np.meshgrid(c, c, indexing="ij")
    steps = sc.episode_slots
    vx = np.broadcast_to(-(yy - sc.area / 2) / sc.area * 20.0, (steps, n, n)).copy()
    vy = np.broadcast_to((xx - sc.area / 2) / sc.area * 20.0, (steps, n, n)).copy()
    return SavedSolution(x=c, y=c, t=np.arange(steps + 1) * sc.slot,
                         m=np.full((steps + 1, n, n), 1.0 / sc.area**2), vx=vx, vy=vy,
                         aoi=np.zeros((steps + 1, sc.num_sensors)),
                         sensors=scenario_sensors(sc))


def policy_for(method: str, sc: Scenario, **sparse):
    """The policy of ``method`` (:data:`METHODS`) on ``sc``; ``sparse`` passes
    ``link_tolerance`` / ``sparse_pairs`` to the assignment rules."""
    if method == "matching":
        from rl.heuristics import Matching
        return Matching(**sparse)
    if method == "mfg":
        from rl.mfg_policy import MFGPolicy
        return MFGPolicy(flow_solution(sc), polling="matching", **sparse)
    if method == "mfhppo-k16":
        from rl.ppo_policy import PPOPolicy, build_network
        from rl.train_config import PPOConfig
        cfg = PPOConfig(candidates=16)
        return PPOPolicy(build_network(sc, cfg), cfg)
    raise ValueError(f"unknown method {method!r}: expected one of {', '.join(METHODS)}")


def slot_seconds(policy, sc: Scenario, slots: int, seed: int = 0) -> dict:
    """Per slot of one episode: wall and CPU seconds of ``policy.act`` plus the core's step,
    over ``slots`` slots after one warm-up slot; the sensors per UAV in its neighbour lists
    (every sensor on a dense path)."""
    from rl.core import SwarmCore

    core = SwarmCore(sc, 1)
    core.reset(np.random.default_rng(seed))
    policy.reset(core, np.random.default_rng(seed + 1))
    core.step(*policy.act(core))  # warm-up: the lists' first build, numba's and torch's
    wall, cpu = time.perf_counter(), time.process_time()
    for _ in range(slots):
        core.step(*policy.act(core))
    wall, cpu = (time.perf_counter() - wall) / slots, (time.process_time() - cpu) / slots
    if not hasattr(policy, "sparse"):  # not an assignment rule (MF-HPPO: its own lists)
        return {"wall_s": wall, "cpu_s": cpu}
    sparse = policy.sparse
    if sparse is not None:
        near = sparse.lists.update(core.state.pos)
        neighbours = float(near.valid.sum() / sc.num_uavs)
    else:
        neighbours = float(sc.num_sensors)
    return {"wall_s": wall, "cpu_s": cpu, "neighbours_per_uav": neighbours,
            "path": "sparse" if sparse is not None else "dense"}
