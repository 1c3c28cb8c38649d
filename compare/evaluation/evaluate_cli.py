"""``mfaoi-compare evaluate-mfg --solution DIR``: run the equilibrium feedback v* with the
continuum polling rule as a controller in the simulator, over seeded episodes with common random
numbers, and write the same evaluation folder as ``train-rl`` (``episodes.csv``,
``summary.json``, ...).

The scenario is the one the solution was computed for (its ``config.toml``); ``--set`` may
restate its values but a value that changes the solved model (any scenario or ``solver.*``
key) is refused, naming the field and both values; ``seed``/``--seed`` is the run's seed and
``heuristics.*`` applies where a heuristic runs. A solution and a scenario that do not
describe the same system (area, sensors, horizon, grid) are refused with a message naming
both.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from compare.evaluation.consistency import pde_average_aoi
from mfg.runs.config import UserInputError, to_mapping
from mfg.runs.results import check_out_dir, results_dir
from mfg.solution_file import SolutionOptions
from rl.eval_files import print_evaluation, write_evaluation
from rl.evaluate import evaluate
from rl.memory import check_evaluation_memory
from rl.mfg_motion import (
    AUTO_EPISODES,
    DEFAULT_HORIZON,
    HORIZON_CHOICES,
    MOTION_RULES,
    Lookahead,
)
from rl.mfg_policy import (
    ASSIGNMENT_RULE,
    POLLING_RULES,
    MFGPolicy,
    controller_pairs,
    load_solution_scenario,
    pick_horizon,
    polling_rule,
    with_value,
)
from rl.sparse_assignment import assignment_summary

PROG = "mfaoi-compare"


def add_solution_options(p: argparse.ArgumentParser) -> None:
    """The options of every subcommand that reads a solution: --solution, --set, --seed,
    --out, --overwrite."""
    p.add_argument("--solution", required=True, metavar="DIR",
                   help="a solve-mfg results folder (solution.npz and config.toml)")
    p.add_argument("--set", dest="overrides", metavar="KEY=VALUE", action="append", default=[],
                   help="restate a setting of the solution (one that changes the solved model"
                        " is refused); heuristics.KEY where a heuristic runs (repeatable)")
    p.add_argument("--seed", type=int, help="the run's seed (default: the solution's)")
    p.add_argument("--out", required=True, metavar="DIR", help="results folder to create")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out folder")


def add_evaluate_mfg_parser(sub) -> None:
    """Add ``mfaoi-compare evaluate-mfg`` to the subcommands."""
    ev = sub.add_parser(
        "evaluate-mfg", help="the MFG policy as a controller in the simulator",
        description="Fly the solved equilibrium feedback v* of a solve-mfg folder in the"
        " simulator, each UAV polling by the chosen rule, over seeded episodes with common"
        " random numbers (the heuristics' and learners' episodes), and write the same"
        " evaluation folder as train-rl: episodes.csv, summary.json (mean ± 95% CI, and the"
        " PDE's own prediction beside it), aoi_over_time.png.")
    add_solution_options(ev)
    ev.add_argument("--eval-episodes", type=int, default=100, help="seeded episodes (100)")
    ev.add_argument("--polling", choices=POLLING_RULES, default=None,
                    help="polling rule. For a solution of the proportional model: sample pi_j"
                         " from the realised ages (its default), its max-weight limit, or"
                         " expected (pi_j from the solution's expected ages, the PDE's own"
                         " rule); for one of the matching model (solver.polling = matching):"
                         " matching, the finite swarm's max-weight assignment on the realised"
                         " ages (its default)")
    ev.add_argument("--motion", choices=MOTION_RULES, default="feedback",
                    help="how the UAVs move: feedback, the equilibrium's v*(x, t) (default);"
                         " lookahead, each UAV's one-slot lookahead of the HJB's step on the"
                         " realised gain of its assigned sensor, then the equilibrium's value"
                         " (needs --polling matching; docs/mfg.md)")
    ev.add_argument("--lookahead-horizon", type=horizon_arg, default=None,
                    metavar="H|auto",
                    help="--motion lookahead: slots of realised gain before the equilibrium's"
                         f" value takes over ({DEFAULT_HORIZON}); auto picks it among"
                         f" {', '.join(map(str, HORIZON_CHOICES))} on {AUTO_EPISODES}"
                         " episodes of its own stream (not the evaluation's)")


def horizon_arg(text: str) -> int | str:
    """``--lookahead-horizon``: ``auto`` or an integer (its range is the lookahead's check)."""
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer in [0, 10000] or auto, got"
                                         f" {text!r}") from None


def solution_options(args: argparse.Namespace) -> SolutionOptions:
    """The solution and scenario options of a command that flies a solution."""
    return SolutionOptions(args.solution, tuple(args.overrides), args.seed)


def cmd_evaluate_mfg(args: argparse.Namespace) -> int:
    """``evaluate-mfg``: fly the solved equilibrium feedback in the simulator with the chosen
    polling rule, evaluate it with common random numbers and write the results folder."""
    if args.eval_episodes < 2:  # a confidence interval needs two episodes
        raise UserInputError(
            f"--eval-episodes = {args.eval_episodes} is out of range: allowed [2, inf]")
    if args.lookahead_horizon is not None and args.motion != "lookahead":
        raise UserInputError(f"--lookahead-horizon {args.lookahead_horizon} does nothing here:"
                             " it acts only with --motion lookahead")
    check_out_dir(args.out, args.overwrite, {"--solution": args.solution})
    sol, scenario, parts = load_solution_scenario(solution_options(args), args.command)
    heuristics = parts["heuristics"]
    sparse = {"link_tolerance": heuristics.link_tolerance,
              "sparse_pairs": heuristics.sparse_pairs}
    # the expected-age rule weighs as the solver did: (a_j p_link)^(1/tau)
    args.polling = polling_rule(parts["solver"].polling, args.polling)
    check_evaluation_memory(scenario, args.eval_episodes, f"{PROG} evaluate-mfg",
                            pairs_per_uav=controller_pairs(args.polling, scenario, **sparse))
    auto = args.lookahead_horizon == "auto"
    given = args.lookahead_horizon not in (None, "auto")
    lookahead = Lookahead(horizon=args.lookahead_horizon if given else DEFAULT_HORIZON)
    if args.motion == "lookahead":
        sol = with_value(args.solution, sol)
        if auto and args.polling == ASSIGNMENT_RULE:  # (MFGPolicy refuses the other rules)
            lookahead = Lookahead(horizon=pick_horizon(sol, scenario, scenario.seed))
    policy = MFGPolicy(sol, polling=args.polling,
                       temperature=parts["solver"].polling_temperature, motion=args.motion,
                       lookahead=lookahead, weight=heuristics.matching_weight, **sparse)
    motion = ({"motion": args.motion} if args.motion == "feedback" else
              {"motion": args.motion, "lookahead_horizon": lookahead.horizon,
               "lookahead_horizon_picked": auto})
    start = time.perf_counter()
    res = evaluate(policy, scenario, args.eval_episodes, scenario.seed)  # checks the match
    pde = pde_average_aoi(sol, scenario.episode_slots)
    config = {**to_mapping(scenario), **{k: to_mapping(v) for k, v in parts.items()}}
    with results_dir(args.out, overwrite=args.overwrite, config=config, seed=scenario.seed,
                     inputs={"--solution": args.solution}) as stage:
        write_evaluation(stage, res, scenario, "mfg", polling=args.polling, **motion,
                         **(assignment_summary(policy, scenario)
                            if args.polling == ASSIGNMENT_RULE else {}),
                         solution=str(Path(args.solution).resolve()),
                         pde_average_aoi=pde, wall_time_s=time.perf_counter() - start)
    print_evaluation("mfg", res, args.out)
    print(f"mfg: the PDE's own prediction ({parts['solver'].polling} polling model) is {pde:.3f} s")
    return 0
