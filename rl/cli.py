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
from collections.abc import Sequence

from mfg.runs.commandline import (
    Parser,
    add_config_options,
    add_output_options,
    add_renamed_option,
    keys_epilog,
    run_command,
)
from mfg.runs.config import UserInputError
from mfg.system.scenario import Scenario
from rl.dqn_config import DQNConfig
from rl.heuristic_run import HeuristicOptions, evaluate_heuristic
from rl.heuristics import HeuristicConfig
from rl.methods import HEURISTICS, LEARNERS
from rl.train_config import PRESETS, PPOConfig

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
    add_output_options(p, "the run's one seed (overrides the config's seed)")
    return p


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

    return TrainOptions(args.algo, args.out, args.preset, args.config,
                        tuple(args.overrides), seed=args.seed,
                        train_episodes=args.train_episodes, eval_episodes=args.eval_episodes,
                        checkpoint_every=args.checkpoint_every, resume=args.resume,
                        overwrite=args.overwrite, progress=not args.no_progress)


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
        from rl.train_command import train_learner

        return train_learner(train_options(args))
    refuse_learner_options(args)
    return evaluate_heuristic(HeuristicOptions(
        args.algo, args.out, args.config, tuple(args.overrides), seed=args.seed,
        eval_episodes=args.eval_episodes, overwrite=args.overwrite,
        progress=not args.no_progress))


def main(argv: Sequence[str] | None = None) -> int:
    """The ``train-rl`` entry point: exit 0, 2 on bad input (one line, nothing written), 130 when
    interrupted."""
    return run_command(_main, "train-rl", argv)


if __name__ == "__main__":
    sys.exit(main())
