"""``train-rl`` for a heuristic as a library call: :func:`evaluate_heuristic` resolves the
scenario and the ``[heuristics]`` table of its :class:`HeuristicOptions`, evaluates the
heuristic through the one run API (:func:`rl.run_api.run`) on seeded episodes with common
random numbers and writes the results folder (config, seed, versions, ``episodes.csv``,
``summary.json``, the figure). The command (:mod:`rl.cli`) and a grid cell's worker
(:mod:`compare.engine.cell_runs`) both call it; torch is never imported."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from mfg.runs.config import UserInputError, load_with_sections, to_mapping
from mfg.runs.results import check_out_dir, results_dir
from mfg.system.scenario import Scenario
from rl.heuristics import HeuristicConfig
from rl.methods import learner_tables, learners_of, make_heuristic
from rl.run_api import Budget, Evaluation, Inputs, run

SECTIONS = {"heuristics": HeuristicConfig}


@dataclass(frozen=True)
class HeuristicOptions:
    """The options of a ``train-rl`` heuristic run: which heuristic, from which settings
    (``--config``, typed ``settings`` by dotted key, ``--set`` pairs over them, ``--seed``
    over all), on how many episodes, and where."""

    algo: str
    out: str | Path  # as given: "" is refused as empty, not taken for "."
    config: str | None = None
    overrides: tuple[str, ...] = ()
    settings: tuple[tuple[str, Any], ...] = ()
    seed: int | None = None
    eval_episodes: int = 100
    overwrite: bool = False
    progress: bool = True


def evaluate_heuristic(opts: HeuristicOptions) -> int:
    """Evaluate the heuristic ``opts.algo`` on ``opts.eval_episodes`` seeded episodes and write
    its results folder; every input is checked before any work or file."""
    from rl.eval_files import print_evaluation, write_evaluation  # matplotlib: not for --help
    from rl.memory import check_evaluation_memory
    from rl.sparse_assignment import assignment_summary

    check_out_dir(opts.out, opts.overwrite)  # fail before any work
    learners = learner_tables()
    scenario, sections = load_with_sections(Scenario, {**SECTIONS, **learners}, opts.config,
                                            opts.overrides, settings=dict(opts.settings))
    for name, config in learners.items():  # known tables, but no heuristic reads them
        if sections.pop(name) != config():
            raise UserInputError(f"[{name}] settings apply to the learners"
                                 f" ({', '.join(learners_of(name))}), not to --algo"
                                 f" {opts.algo}")
    if opts.seed is not None:
        scenario = replace(scenario, seed=opts.seed)
    inputs = Inputs(heuristics=sections["heuristics"])
    probe = make_heuristic(opts.algo, inputs.heuristics)
    pairs = getattr(probe, "pairs_per_uav", None)  # a policy on neighbour lists says how many
    check_evaluation_memory(scenario, opts.eval_episodes, f"train-rl --algo {opts.algo}",
                            pairs_per_uav=pairs(scenario) if pairs else None)
    config = {**to_mapping(scenario), **{k: to_mapping(v) for k, v in sections.items()}}
    start = time.perf_counter()
    with results_dir(opts.out, overwrite=opts.overwrite, config=config,
                     seed=scenario.seed) as stage:
        record = run(opts.algo, scenario, Budget(eval_episodes=opts.eval_episodes),
                     scenario.seed, Evaluation(progress=f"evaluate {opts.algo}"
                                               if opts.progress else None), inputs)
        write_evaluation(stage, record.result, scenario, opts.algo,
                         **assignment_summary(record.policy, scenario),
                         wall_time_s=time.perf_counter() - start)
    print_evaluation(opts.algo, record.result, opts.out)
    return 0
