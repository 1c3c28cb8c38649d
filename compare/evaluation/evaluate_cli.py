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

from compare.evaluation.mfg_flight import FlightOptions, evaluate_mfg
from mfg.runs.commandline import add_output_options, add_set_option
from mfg.solution_file import SolutionOptions
from rl.mfg_motion import AUTO_EPISODES, DEFAULT_HORIZON, HORIZON_CHOICES, MOTION_RULES
from rl.mfg_policy import POLLING_RULES

SOLUTION_SEED_HELP = "the run's seed (default: the solution's)"


def add_solution_options(p: argparse.ArgumentParser) -> None:
    """The options of every subcommand that reads a solution: --solution, --set, --seed,
    --out, --overwrite."""
    p.add_argument("--solution", required=True, metavar="DIR",
                   help="a solve-mfg results folder (solution.npz and config.toml)")
    add_set_option(p, "restate a setting of the solution (one that changes the solved model"
                      " is refused); heuristics.KEY where a heuristic runs (repeatable)")
    add_output_options(p, SOLUTION_SEED_HELP)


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
    """``evaluate-mfg``: its command line as :class:`FlightOptions`, run by
    :func:`compare.evaluation.mfg_flight.evaluate_mfg`."""
    return evaluate_mfg(FlightOptions(solution_options(args), args.out,
                                      args.eval_episodes, args.polling, args.motion,
                                      args.lookahead_horizon, args.overwrite))
