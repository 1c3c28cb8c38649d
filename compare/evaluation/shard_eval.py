"""The shards of ``mfaoi-compare evaluate-sharded`` (the command:
:mod:`compare.evaluation.shard_cli`): each shard a contiguous range of
:func:`rl.evaluate.evaluate`'s batches (:mod:`rl.shards`), run as one Ray task on the scheduler
of ``mfaoi-sweep`` or one after another here; joined, they equal the one-call evaluation with
the same batch size, episode by episode (tests/test_shard_eval.py).
"""

from __future__ import annotations

from typing import Any

from mfg.runs.config import from_mapping, to_mapping
from mfg.system.scenario import Scenario
from rl.evaluate import EvalResult
from rl.heuristics import HeuristicConfig
from rl.methods import make_heuristic
from rl.shards import evaluate_batches, join, shard_ranges


def shard_task(algo: str, scenario: dict[str, Any], heuristics: dict[str, Any], episodes: int,
               batch_size: int, first: int, last: int) -> EvalResult:
    """One shard, from plain mappings (what a Ray task receives): batches [first, last)."""
    sc = from_mapping(Scenario, scenario)
    policy = make_heuristic(algo, from_mapping(HeuristicConfig, heuristics))
    return evaluate_batches(policy, sc, episodes, sc.seed, first, last, batch_size=batch_size)


def run_shards(algo: str, scenario: Scenario, heuristics: HeuristicConfig, episodes: int,
               batch_size: int, shards: int, backend: str = "local", workers: int = 2,
               address: str | None = None) -> EvalResult:
    """The evaluation in up to ``shards`` shards on ``backend``, joined in batch order."""
    ranges = shard_ranges(episodes, batch_size, shards)
    args = [(algo, to_mapping(scenario), to_mapping(heuristics), episodes, batch_size, a, b)
            for a, b in ranges]
    from compare.engine.schedule import dispatch, local_backend, ray_backend

    results: dict[int, EvalResult] = {}

    def collect(k: int, result: EvalResult) -> bool:
        results[k] = result
        return True

    dispatch(backend, list(range(len(args))), {
        # one shard after another in a thread of this process
        "local": lambda: (local_backend(1, lambda k, _sup: shard_task(*args[k])),
                          lambda _k, fut: fut.result()),
        "ray": lambda: (ray_backend(workers, address, shard_task,
                                    lambda k: ({"num_cpus": 1}, args[k])),
                        lambda _k, fut: fut.result())}, collect)
    return join([results[k] for k in range(len(args))])
