"""The relaxation floor of docs/model.md §4b: a lower bound on every policy's average AoI.

Relax the system so that every poll succeeds from anywhere (p_link = q = 1, capacity 1): each
slot then refreshes exactly I sensors of the UAVs' choosing. Refreshing the I oldest is optimal
for that relaxation (an exchange argument: refreshing an older sensor instead of a younger one
lowers every later age sum), so its average AoI bounds the simulator's from below for any policy
on the same initial ages. :func:`relaxation_floor` replays the evaluation's random numbers, so
the floor of a seed is that of exactly the episodes :func:`rl.evaluate.evaluate` scores.
"""

from __future__ import annotations

import numpy as np

from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.evaluate import EvalResult, evaluate


def oldest_first_costs(aoi0: np.ndarray, num_uavs: int, slots: int, slot: float) -> np.ndarray:
    """(slots, K) the swarm's average AoI after each slot when the ``num_uavs`` oldest of the
    (K, J) initial ages ``aoi0`` are refreshed every slot (A <- slot, the others A + slot)."""
    a = np.array(aoi0, dtype=float)
    if a.ndim != 2 or not np.all(np.isfinite(a)):
        raise ValueError("aoi0 must be a finite (episodes, sensors) array")
    k, j = a.shape
    rows = np.arange(k)[:, None]
    costs = np.empty((slots, k))
    for t in range(slots):
        a += slot
        if num_uavs >= j:
            a[:] = slot
        elif num_uavs > 0:
            oldest = np.argpartition(a, j - num_uavs, axis=1)[:, j - num_uavs:]
            a[rows, oldest] = slot
        costs[t] = a.mean(axis=1)
    return costs


class Replay:
    """Hover and poll sensor 0: a policy that only replays the evaluation's random numbers
    (the episodes' initial ages and UAV starts, which the floor and rl.bound need)."""

    name = "floor"

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Nothing to set up."""

    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Hover, every UAV polling sensor 0."""
        zero = np.zeros((core.batch_size, core.num_uavs))
        return zero, zero, zero.astype(np.int64)


def evaluation_initial_ages(scenario: Scenario, episodes: int, seed: int, *,
                            batch_size: int = 64, sensors: np.ndarray | None = None
                            ) -> np.ndarray:
    """(K, J) the initial ages of the K episodes that ``evaluate(..., episodes, seed,
    batch_size=...)`` scores (every policy sees the same ones: common random numbers)."""
    return evaluate(Replay(), scenario, episodes, seed, batch_size=batch_size,
                    sensors=sensors).initial_aoi


def relaxation_floor(scenario: Scenario, episodes: int, seed: int, *, batch_size: int = 64,
                     sensors: np.ndarray | None = None) -> EvalResult:
    """The floor as an :class:`~rl.evaluate.EvalResult` (policy ``floor``) on the very episodes
    ``evaluate`` scores with this seed, episode count and batch size."""
    aoi0 = evaluation_initial_ages(scenario, episodes, seed, batch_size=batch_size,
                                   sensors=sensors)
    return floor_of(aoi0, scenario)


def floor_of(aoi0: np.ndarray, scenario: Scenario) -> EvalResult:
    """The floor (policy ``floor``) of episodes with the (K, J) initial ages ``aoi0``, e.g. an
    evaluation's ``initial_aoi``."""
    costs = oldest_first_costs(aoi0, scenario.num_uavs, scenario.episode_slots, scenario.slot)
    return EvalResult(policy="floor", avg_aoi=costs.mean(axis=0), peak_aoi=costs.max(axis=0),
                      clipped=np.zeros(len(aoi0), dtype=np.int64), costs=costs,
                      initial_aoi=np.array(aoi0, dtype=float))
