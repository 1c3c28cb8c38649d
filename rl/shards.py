"""An evaluation in shards: contiguous ranges of :func:`rl.evaluate.evaluate`'s batches, each
computable on its own (another process, another machine), joined into the very result that one
``evaluate`` call gives.

``evaluate`` draws its episodes batch after batch from one environment stream (and gives the
policy's ``reset`` one policy stream), so batch k's episodes depend on every draw before them.
The simulator draws the same numbers each slot whatever the actions (common random numbers), so
a shard that starts at batch k replays batches 0..k-1 with a hovering stand-in, which draws
exactly what any policy's episodes draw at O(I) per slot (the policy's O(I K) work is skipped),
and calls the policy's ``reset`` on each so that its own stream advances as in one call. The
joined result equals ``evaluate``'s for every policy that draws from its stream only in ``reset``
(the heuristics but ``rstd``, the MFG controller, the learners: their sampling generator is
seeded there); ``rstd`` draws while it acts, so its shards are equal in distribution only.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.evaluate import EvalResult, episode_rngs, run_episodes
from rl.policy import Policy


class _Replay:
    """Hover and poll sensor 0: replays a batch's random numbers without a policy's work."""

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        pass

    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        zero = np.zeros((core.batch_size, core.num_uavs))
        return zero, zero, zero.astype(np.int64)


def batch_sizes(episodes: int, batch_size: int) -> list[int]:
    """The batches ``evaluate(episodes, batch_size=...)`` runs, in order."""
    if episodes < 1 or batch_size < 1:
        raise ValueError(f"episodes = {episodes} and batch_size = {batch_size}: allowed [1, inf]")
    full, rest = divmod(episodes, batch_size)
    return [batch_size] * full + ([rest] if rest else [])


def shard_ranges(episodes: int, batch_size: int, shards: int) -> list[tuple[int, int]]:
    """Up to ``shards`` contiguous ranges [first, last) of the batches, as even as they go."""
    n = len(batch_sizes(episodes, batch_size))
    cuts = np.linspace(0, n, min(shards, n) + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(cuts[:-1], cuts[1:], strict=True) if b > a]


def evaluate_batches(policy: Policy, scenario: Scenario, episodes: int, seed: int,
                     first: int, last: int, *, policy_seed: int | None = None,
                     batch_size: int = 64, sensors: np.ndarray | None = None) -> EvalResult:
    """Batches [first, last) of ``evaluate(policy, scenario, episodes, seed, ...)`` (module doc)."""
    sizes = batch_sizes(episodes, batch_size)
    if not 0 <= first < last <= len(sizes):
        raise ValueError(f"batches [{first}, {last}) out of range: {len(sizes)} batches")
    env_rng, policy_rng = episode_rngs(seed)
    if policy_seed is not None and policy_seed != seed:
        _, policy_rng = episode_rngs(policy_seed)
    cores: dict[int, SwarmCore] = {}
    curves, clips, starts, positions = [], [], [], []

    def core_of(b: int) -> SwarmCore:
        if b not in cores:
            cores[b] = SwarmCore(scenario, b, sensors=sensors)
        return cores[b]

    def watch(core: SwarmCore) -> None:
        if core.state.t == 0:  # the floor's and the bound's inputs, as evaluate() keeps them
            starts.append(core.state.aoi.copy())
            positions.append(core.state.pos.copy())

    for k, b in enumerate(sizes[:last]):
        core = core_of(b)
        if k < first:  # replay: the same draws, and the policy's stream advanced by its reset
            run_episodes(_Replay(), core, env_rng, policy_rng)
            policy.reset(core, policy_rng)
            continue
        cost, clipped = run_episodes(policy, core, env_rng, policy_rng, watch)
        curves.append(cost)
        clips.append(clipped)
    cost = np.concatenate(curves, axis=1)
    return EvalResult(policy=getattr(policy, "name", type(policy).__name__),
                      avg_aoi=cost.mean(axis=0), peak_aoi=cost.max(axis=0),
                      clipped=np.concatenate(clips), costs=cost,
                      initial_aoi=np.concatenate(starts), start_pos=np.concatenate(positions),
                      sensors=next(iter(cores.values())).sensors.copy())


def join(parts: Sequence[EvalResult]) -> EvalResult:
    """The shards' results, in batch order, as one :class:`EvalResult`."""
    return EvalResult(policy=parts[0].policy,
                      avg_aoi=np.concatenate([p.avg_aoi for p in parts]),
                      peak_aoi=np.concatenate([p.peak_aoi for p in parts]),
                      clipped=np.concatenate([p.clipped for p in parts]),
                      costs=np.concatenate([p.costs for p in parts], axis=1),
                      initial_aoi=np.concatenate([p.initial_aoi for p in parts]),
                      start_pos=np.concatenate([p.start_pos for p in parts]),
                      sensors=parts[0].sensors)
