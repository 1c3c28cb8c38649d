"""Evaluate any policy over K seeded episodes with common random numbers.

The environment's randomness (starts, initial ages, motion noise, poll outcomes) and the
policy's own randomness come from two separate streams of one seed, and the simulator draws the
same numbers each slot whatever the actions, so two policies evaluated with the same seed and K
face exactly the same episodes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mfg.runs.intervals import mean_ci95
from mfg.system.layouts import seed_streams
from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.policy import Policy

SEED_MAX = 2**63 - 1  # the seed setting's range (mfg.system.scenario)


def episode_rngs(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """(environment rng, policy rng) for the episodes of a run with this seed."""
    env_ss, policy_ss = seed_streams(seed)[1].spawn(2)
    return np.random.default_rng(env_ss), np.random.default_rng(policy_ss)


@dataclass
class EvalResult:
    """Per-episode scores and their summary."""

    policy: str
    avg_aoi: np.ndarray  # (K,) time-average of the swarm's average AoI, s
    peak_aoi: np.ndarray  # (K,) largest swarm-average AoI over the episode, s
    clipped: np.ndarray  # (K,) actions whose speed was clipped
    costs: np.ndarray  # (T, K) the swarm's average AoI c(t) per slot and episode, s
    initial_aoi: np.ndarray | None = None  # (K, J) every episode's A(0), s (the floor's input)
    start_pos: np.ndarray | None = None  # (K, I, 2) every episode's UAV starts, m (rl.bound's)
    sensors: np.ndarray | None = None  # (J, 2) the sensors the episodes ran on, m

    @property
    def mean(self) -> float:
        """Mean over episodes of the episode-average AoI, s."""
        return mean_ci95(self.avg_aoi)[0]

    @property
    def ci95(self) -> float:
        """Half-width of the 95% confidence interval of :attr:`mean`, s."""
        return mean_ci95(self.avg_aoi)[1]

    def summary(self) -> dict:
        """The ``summary.json`` entries: policy, episodes, mean and 95% CI of the average and peak
        AoI, clipped actions."""
        m, h = mean_ci95(self.avg_aoi)
        pm, ph = mean_ci95(self.peak_aoi)
        return {
            "policy": self.policy, "episodes": len(self.avg_aoi),
            "avg_aoi_mean": m, "avg_aoi_ci95": h,
            "peak_aoi_mean": pm, "peak_aoi_ci95": ph,
            "clipped_actions": int(self.clipped.sum()),
        }


def run_episodes(policy: Policy, core: SwarmCore, env_rng: np.random.Generator,
                 policy_rng: np.random.Generator,
                 observer: Callable[[SwarmCore], None] | None = None,
                 ) -> tuple[np.ndarray, np.ndarray]:
    """One batch of B episodes: returns the cost per slot (T, B) and clipped counts (B,).

    ``observer(core)``, if given, sees the state after the reset and after every slot."""
    core.reset(env_rng)
    policy.reset(core, policy_rng)
    if observer is not None:
        observer(core)
    costs, clipped = [], np.zeros(core.batch_size, dtype=np.int64)
    done = False
    while not done:
        res = core.step(*policy.act(core))
        costs.append(res.cost)
        clipped += res.clipped.sum(axis=1)
        done = res.done
        if observer is not None:
            observer(core)
    return np.stack(costs), clipped


def evaluate(policy: Policy, scenario: Scenario, episodes: int, seed: int, *,
             policy_seed: int | None = None, batch_size: int = 64,
             sensors: np.ndarray | None = None,
             progress: Callable[[int], None] | None = None,
             observer: Callable[[SwarmCore], None] | None = None) -> EvalResult:
    """Run ``policy`` for ``episodes`` episodes of ``scenario`` (in batches) from ``seed``.

    The episodes are the environment stream of ``seed``; the policy's own randomness is the
    policy stream of ``policy_seed`` (default ``seed``). An experiment scores every run of
    every method on the episodes of one evaluation seed with ``policy_seed`` the run's seed
    (common random numbers across methods and runs, :mod:`compare.seeds.cells`)."""
    if episodes < 1:
        raise ValueError(f"episodes = {episodes} is out of range: allowed [1, inf]")
    for name, value in (("seed", seed), ("policy_seed", policy_seed)):
        if value is not None and not 0 <= value <= SEED_MAX:
            raise ValueError(f"{name} = {value} is out of range: allowed [0, {SEED_MAX}]")
    env_rng, policy_rng = episode_rngs(seed)
    if policy_seed is not None and policy_seed != seed:
        _, policy_rng = episode_rngs(policy_seed)
    curves, clips, starts, positions = [], [], [], []
    cores: dict[int, SwarmCore] = {}

    def watch(core: SwarmCore) -> None:
        if core.state.t == 0:  # the initial ages and starts, which the floor (rl.floor) and
            starts.append(core.state.aoi.copy())  # the bound (rl.bound) need
            positions.append(core.state.pos.copy())
        if observer is not None:
            observer(core)

    left = episodes
    while left > 0:
        b = min(batch_size, left)
        if b not in cores:
            cores[b] = SwarmCore(scenario, b, sensors=sensors)
        cost, clipped = run_episodes(policy, cores[b], env_rng, policy_rng, watch)
        curves.append(cost)
        clips.append(clipped)
        left -= b
        if progress is not None:
            progress(b)
    cost = np.concatenate(curves, axis=1)  # (T, K)
    return EvalResult(policy=getattr(policy, "name", type(policy).__name__),
                      avg_aoi=cost.mean(axis=0), peak_aoi=cost.max(axis=0),
                      clipped=np.concatenate(clips), costs=cost,
                      initial_aoi=np.concatenate(starts), start_pos=np.concatenate(positions),
                      sensors=next(iter(cores.values())).sensors.copy())
