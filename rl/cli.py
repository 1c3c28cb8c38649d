"""``train-rl``: train a learner, or evaluate a heuristic, and write a results folder.

Heuristics (no learning): ``rstd``, ``namas``, ``greedy``, ``circular``. The folder holds the
resolved config, the seed, package versions, ``episodes.csv`` (one row per evaluation episode),
``summary.json`` (mean ± 95% CI of the average and peak AoI) and ``aoi_over_time.png``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from dataclasses import replace

from tqdm import tqdm

from mfg.commandline import Parser, add_config_options, keys_epilog, run_command
from mfg.config import UserInputError, load_with_sections, to_mapping
from mfg.results import check_out_dir, results_dir
from mfg.scenario import Scenario
from rl.eval_files import print_evaluation, write_evaluation
from rl.evaluate import evaluate
from rl.heuristics import HEURISTICS, HeuristicConfig, make_heuristic

SECTIONS = {"heuristics": HeuristicConfig}


def build_parser() -> Parser:
    p = Parser(
        prog="train-rl",
        description="Train or evaluate a swarm controller on the UAV-AoI simulator.",
        epilog=keys_epilog(("Scenario", Scenario), ("Heuristics", HeuristicConfig)),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--algo", required=True, choices=HEURISTICS,
                   help="controller: " + ", ".join(HEURISTICS))
    add_config_options(p)
    p.add_argument("--episodes", type=int,
                   help="training episodes (learners only: heuristics do not train)")
    p.add_argument("--eval-episodes", type=int, default=100,
                   help="seeded evaluation episodes, common random numbers (default 100)")
    p.add_argument("--seed", type=int, help="the run's one seed (overrides the config's seed)")
    p.add_argument("--out", required=True, metavar="DIR", help="results folder to create")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out folder")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return p


def evaluate_heuristic(args: argparse.Namespace, scenario: Scenario,
                       sections: dict) -> int:
    policy = make_heuristic(args.algo, sections["heuristics"])
    config = {**to_mapping(scenario), **{k: to_mapping(v) for k, v in sections.items()}}
    start = time.perf_counter()
    with results_dir(args.out, overwrite=args.overwrite, config=config,
                     seed=scenario.seed) as stage:
        with tqdm(total=args.eval_episodes, desc=f"evaluate {args.algo}", unit="ep",
                  disable=args.no_progress or None) as bar:
            res = evaluate(policy, scenario, args.eval_episodes, scenario.seed,
                           progress=bar.update)
            bar.set_postfix(avg_aoi=f"{res.mean:.3f}")
        write_evaluation(stage, res, scenario, args.algo,
                         wall_time_s=time.perf_counter() - start)
    print_evaluation(args.algo, res, args.out)
    return 0


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    if args.eval_episodes < 1:
        raise UserInputError(
            f"--eval-episodes = {args.eval_episodes} is out of range: allowed [1, inf]")
    if args.algo in HEURISTICS and args.episodes is not None:
        raise UserInputError(f"--episodes: {args.algo} is a heuristic and does not train;"
                             " use --eval-episodes")
    check_out_dir(args.out, args.overwrite)  # fail before any work
    scenario, sections = load_with_sections(Scenario, SECTIONS, args.config, args.overrides)
    if args.seed is not None:
        scenario = replace(scenario, seed=args.seed)
    return evaluate_heuristic(args, scenario, sections)


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(_main, "train-rl", argv)


if __name__ == "__main__":
    sys.exit(main())
