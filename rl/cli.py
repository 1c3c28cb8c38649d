"""``train-rl``: train a learner, or evaluate a heuristic, and write a results folder.

Heuristics (no learning): ``rstd``, ``namas``, ``greedy``, ``circular``. The folder holds the
resolved config, the seed, package versions, ``episodes.csv`` (one row per evaluation episode),
``summary.json`` (mean ± 95% CI of the average and peak AoI) and ``aoi_over_time.png``.

Learners: ``mfhppo``, ``mfhppo-nolstm``, ``ppo``, ``madqn`` (see :mod:`rl.train_run`): they
train for ``--train-episodes`` episodes, then evaluate as the heuristics do; their folder adds
``metrics.csv``, ``checkpoint.pt``, ``policy.pt`` and ``learning_curve.png``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from mfg.runs.commandline import (
    Parser,
    add_config_options,
    add_renamed_option,
    keys_epilog,
    run_command,
)
from mfg.runs.config import UserInputError, load_with_sections, to_mapping
from mfg.runs.progress import progress
from mfg.runs.results import check_out_dir, check_out_path, out_lock, results_dir
from mfg.system.scenario import Scenario
from rl.dqn_config import DQNConfig
from rl.heuristics import HeuristicConfig
from rl.methods import HEURISTICS, LEARNERS, make_heuristic
from rl.train_config import PRESETS, PPOConfig

SECTIONS = {"heuristics": HeuristicConfig}
ALGOS = (*HEURISTICS, *LEARNERS)
CHECKPOINT_EVERY = 100  # episodes between a learner's periodic checkpoints (--checkpoint-every)


def build_parser() -> Parser:
    """The ``train-rl`` argument parser; its epilog lists every config key with its range and
    source."""
    p = Parser(
        prog="train-rl",
        description="Train or evaluate a swarm controller on the UAV-AoI simulator.",
        epilog=keys_epilog(("Scenario", Scenario), ("Heuristics", HeuristicConfig, "heuristics"),
                           ("PPO learners", PPOConfig, "ppo"), ("MADQN", DQNConfig, "madqn")),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--algo", required=True, choices=ALGOS,
                   help="controller: " + ", ".join(ALGOS))
    add_config_options(p)
    add_renamed_option(p, "--train-episodes", "--episodes", type=int, default=None,
                       metavar="N",
                       help="learners: training episodes (default 3000, the paper's), rounded"
                            " up to whole updates of ppo.num_envs episodes; heuristics do not"
                            " train")
    p.add_argument("--eval-episodes", type=int, default=100, metavar="K",
                   help="seeded evaluation episodes, common random numbers (default 100)")
    p.add_argument("--preset", default=None, choices=tuple(PRESETS),
                   help="PPO learners: named settings: default (sensor-centric network,"
                   " difference reward), announce (+ 4 announce-and-revise rounds),"
                   " announce-myopic (+ speed as a multiple of greedy's flight speed), literal"
                   " (the paper's flat per-agent design, team reward), paper / paper-literal"
                   " (Table II's numbers on either); docs/rl.md")
    p.add_argument("--resume", action="store_true",
                   help="learners: continue the interrupted run of --out from its checkpoint")
    p.add_argument("--checkpoint-every", type=int, default=None, metavar="K",
                   help=f"learners: write a checkpoint every K episodes (default"
                        f" {CHECKPOINT_EVERY})")
    p.add_argument("--seed", type=int, help="the run's one seed (overrides the config's seed)")
    p.add_argument("--out", required=True, metavar="DIR", help="results folder to create")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out folder")
    return p


def evaluate_heuristic(args: argparse.Namespace, scenario: Scenario,
                       sections: dict) -> int:
    """Evaluate the heuristic ``--algo`` on ``--eval-episodes`` seeded episodes and write its
    results folder (config, seed, versions, episodes.csv, summary.json, figure)."""
    from rl.eval_files import print_evaluation, write_evaluation  # matplotlib: not for --help
    from rl.evaluate import evaluate
    from rl.sparse_assignment import assignment_summary

    policy = make_heuristic(args.algo, sections["heuristics"])
    config = {**to_mapping(scenario), **{k: to_mapping(v) for k, v in sections.items()}}
    start = time.perf_counter()
    with results_dir(args.out, overwrite=args.overwrite, config=config,
                     seed=scenario.seed) as stage:
        with progress(args.eval_episodes, f"evaluate {args.algo}",
                      enabled=not args.no_progress, prog="train-rl") as bar:
            res = evaluate(policy, scenario, args.eval_episodes, scenario.seed,
                           progress=bar.update)
            bar.set_postfix_str(f"evaluation avg AoI {res.mean:.3f} s over"
                                f" {args.eval_episodes} episodes")
        write_evaluation(stage, res, scenario, args.algo, **assignment_summary(policy, scenario),
                         wall_time_s=time.perf_counter() - start)
    print_evaluation(args.algo, res, args.out)
    return 0


def refuse_learner_options(args: argparse.Namespace) -> None:
    """A heuristic does not train: the options that only shape training are refused instead
    of ignored (one line naming the option, exit 2)."""
    given = [name for name, on in (("--train-episodes", args.train_episodes is not None),
                                   ("--preset", args.preset is not None),
                                   ("--resume", args.resume),
                                   ("--checkpoint-every", args.checkpoint_every is not None))
             if on]
    if given:
        raise UserInputError(f"{given[0]}: {args.algo} is a heuristic and does not train;"
                             f" {given[0]} applies to the learners ({', '.join(LEARNERS)}),"
                             " a heuristic takes --eval-episodes")


def train_options(args: argparse.Namespace):
    """The parsed command line of a learner run as :class:`rl.train_run.TrainOptions`
    (``--preset`` and ``--checkpoint-every`` already given their defaults)."""
    from rl.train_run import TrainOptions  # torch: not for --help

    return TrainOptions(args.algo, Path(args.out), args.preset, args.config,
                        tuple(args.overrides), args.seed, args.train_episodes,
                        args.eval_episodes, args.checkpoint_every, args.resume,
                        args.overwrite, not args.no_progress)


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    if args.eval_episodes < 2:  # a confidence interval needs two episodes
        raise UserInputError(
            f"--eval-episodes = {args.eval_episodes} is out of range: allowed [2, inf]")
    if args.algo in LEARNERS:
        args.preset = args.preset or "default"
        args.checkpoint_every = (CHECKPOINT_EVERY if args.checkpoint_every is None
                                 else args.checkpoint_every)
        # Imported here: torch takes seconds to load, and heuristics do not need it.

        from rl.train_run import train_learner

        out = check_out_path(args.out)  # never the working folder, home, ...
        with out_lock(out):  # one run at a time on --out (and its .training folder)
            return train_learner(train_options(args))
    refuse_learner_options(args)
    check_out_dir(args.out, args.overwrite)  # fail before any work
    scenario, sections = load_with_sections(Scenario, SECTIONS, args.config, args.overrides)
    if args.seed is not None:
        scenario = replace(scenario, seed=args.seed)
    from rl.memory import check_evaluation_memory

    policy = make_heuristic(args.algo, sections["heuristics"])
    pairs = getattr(policy, "pairs_per_uav", None)  # a policy on neighbour lists says how many
    check_evaluation_memory(scenario, args.eval_episodes, f"train-rl --algo {args.algo}",
                            pairs_per_uav=pairs(scenario) if pairs else None)
    return evaluate_heuristic(args, scenario, sections)


def main(argv: Sequence[str] | None = None) -> int:
    """The ``train-rl`` entry point: exit 0, 2 on bad input (one line, nothing written), 130 when
    interrupted."""
    return run_command(_main, "train-rl", argv)


if __name__ == "__main__":
    sys.exit(main())
