"""``mfaoi-compare evaluate-sharded``, the command (the shards themselves:
:mod:`compare.evaluation.shard_eval`): a heuristic's evaluation of a large swarm in shards, on
this machine or over Ray, with the numbers of one ``train-rl --algo NAME`` run.

The episodes are :func:`rl.evaluate.evaluate`'s batches (``--batch-size`` episodes each, 64 as
``train-rl``'s); each shard is a contiguous range of them (:mod:`rl.shards`), one Ray task per
shard on the scheduler of ``mfaoi-sweep`` (:func:`compare.engine.schedule.ray_backend`: a
cluster at ``--ray-address``, or a local Ray instance of ``--workers`` CPUs), or one after
another here with ``--backend local``. The joined result equals the one-call evaluation with
the same batch size, episode by episode (tests/test_shard_eval.py), and is written as
``train-rl`` writes an evaluation (episodes.csv, summary.json, aoi_over_time.png).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

from compare.engine.schedule import BACKENDS
from compare.evaluation.shard_eval import run_shards
from mfg.runs.commandline import add_config_options, add_output_options
from mfg.runs.config import UserInputError, load_with_sections, to_mapping
from mfg.runs.results import check_out_dir, results_dir
from mfg.system.scenario import Scenario
from rl.eval_files import print_evaluation, write_evaluation
from rl.heuristics import HeuristicConfig
from rl.memory import check_evaluation_memory
from rl.methods import HEURISTICS, make_heuristic
from rl.shards import shard_ranges
from rl.sparse_assignment import assignment_summary


def add_parser(sub) -> None:
    """Add ``mfaoi-compare evaluate-sharded`` to the subcommands."""
    p = sub.add_parser(
        "evaluate-sharded", help="a heuristic's evaluation in shards, here or over Ray",
        description="Evaluate a heuristic on seeded episodes split into shards of whole"
        " batches, run here one after another (--backend local) or as Ray tasks (--backend"
        " ray); the numbers equal one train-rl --algo NAME run with the same --batch-size,"
        " and the folder is the one train-rl writes.")
    p.add_argument("--algo", required=True, choices=HEURISTICS, help="the heuristic")
    add_config_options(p)
    p.add_argument("--eval-episodes", type=int, default=100, metavar="K",
                   help="seeded evaluation episodes, common random numbers (default 100)")
    p.add_argument("--batch-size", type=int, default=64, metavar="B",
                   help="episodes simulated together (default 64, train-rl's); a shard holds"
                        " whole batches, so B = 1 lets every episode go to its own task")
    p.add_argument("--shards", type=int, default=None, metavar="N",
                   help="shards (default: --workers)")
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="local: the shards one after another here; ray: one Ray task each")
    p.add_argument("--workers", type=int, default=2, metavar="N",
                   help="CPUs of the local Ray instance (default 2)")
    p.add_argument("--ray-address", default=None, metavar="ADDR",
                   help="--backend ray: join this cluster instead of starting Ray here")
    add_output_options(p, "the run's one seed (overrides the config's seed)")


def _check(args: argparse.Namespace) -> None:
    for name, value, lo in (("--eval-episodes", args.eval_episodes, 2),
                            ("--batch-size", args.batch_size, 1), ("--workers", args.workers, 1),
                            ("--shards", args.shards if args.shards is not None else 1, 1)):
        if value < lo:
            raise UserInputError(f"{name} = {value} is out of range: allowed [{lo}, inf]")
    if args.ray_address and args.backend != "ray":
        raise UserInputError("--ray-address needs --backend ray")
    if args.backend == "ray":
        try:
            import ray  # noqa: F401  (optional extra)
        except ImportError:
            raise UserInputError("--backend ray needs the ray extra (pip install -e"
                                 " '.[ray]')") from None


def cmd_evaluate_sharded(args: argparse.Namespace) -> int:
    """``evaluate-sharded``: run the shards, join them and write the evaluation folder."""
    _check(args)
    check_out_dir(args.out, args.overwrite)
    scenario, sections = load_with_sections(Scenario, {"heuristics": HeuristicConfig},
                                            args.config, args.overrides)
    if args.seed is not None:
        scenario = replace(scenario, seed=args.seed)
    heuristics = sections["heuristics"]
    pairs = getattr(make_heuristic(args.algo, heuristics), "pairs_per_uav", None)
    check_evaluation_memory(scenario, args.eval_episodes, f"evaluate-sharded --algo {args.algo}",
                            batch=args.batch_size,
                            pairs_per_uav=pairs(scenario) if pairs else None)
    start = time.perf_counter()
    res = run_shards(args.algo, scenario, heuristics, args.eval_episodes, args.batch_size,
                     args.shards or args.workers, args.backend, args.workers, args.ray_address)
    config = {**to_mapping(scenario), **{k: to_mapping(v) for k, v in sections.items()}}
    with results_dir(args.out, overwrite=args.overwrite, config=config,
                     seed=scenario.seed) as stage:
        write_evaluation(stage, res, scenario, args.algo, batch_size=args.batch_size,
                         **assignment_summary(make_heuristic(args.algo, heuristics), scenario),
                         shards=len(shard_ranges(args.eval_episodes, args.batch_size,
                                                 args.shards or args.workers)),
                         backend=args.backend, wall_time_s=time.perf_counter() - start)
    print_evaluation(args.algo, res, args.out)
    return 0
