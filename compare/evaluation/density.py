"""The empirical UAV density of a policy run in the simulator, binned on the PDE's grid."""

from __future__ import annotations

import numpy as np

from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.evaluate import EvalResult, evaluate
from rl.policy import Policy


def bin_positions(pos: np.ndarray, n: int, length: float) -> np.ndarray:
    """(n, n) density (Σ m h² = 1) of the points ``pos`` (..., 2) on the n×n grid of [0, L]²."""
    pts = pos.reshape(-1, 2)
    h = length / n
    idx = np.clip((pts / h).astype(np.int64), 0, n - 1)  # a point on the far wall: last cell
    counts = np.bincount(idx[:, 0] * n + idx[:, 1], minlength=n * n).reshape(n, n)
    return counts / (len(pts) * h * h)


def episode_positions(policy: Policy, scenario: Scenario, episodes: int, seed: int,
                      sensors: np.ndarray | None = None, progress=None
                      ) -> tuple[np.ndarray, EvalResult]:
    """(T+1, K, I, 2) positions of every UAV of ``episodes`` seeded episodes, per slot (t = 0 is
    the start), and the evaluation of the same episodes."""
    frames: list[list[np.ndarray]] = []

    def record(core: SwarmCore) -> None:
        t = core.state.t
        if t == len(frames):
            frames.append([])
        frames[t].append(core.state.pos.copy())

    res = evaluate(policy, scenario, episodes, seed, sensors=sensors, observer=record,
                   progress=progress)
    return np.stack([np.concatenate(f) for f in frames]), res


def positions_density(positions: np.ndarray, n: int, length: float) -> np.ndarray:
    """(T+1, n, n) density per slot of (T+1, ..., 2) positions."""
    return np.stack([bin_positions(p, n, length) for p in positions])


def empirical_density(policy: Policy, scenario: Scenario, n: int, episodes: int, seed: int,
                      sensors: np.ndarray | None = None, progress=None
                      ) -> tuple[np.ndarray, EvalResult]:
    """(T+1, n, n) density of all UAVs of ``episodes`` seeded episodes, per slot (t = 0 is the
    start), and the evaluation of the same episodes."""
    positions, res = episode_positions(policy, scenario, episodes, seed, sensors, progress)
    return positions_density(positions, n, scenario.area), res
