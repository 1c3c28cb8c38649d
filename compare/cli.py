"""``mfaoi-compare``: the MFG equilibrium against the simulator and the learners.

Subcommands:

- ``evaluate-mfg --solution DIR``: run the equilibrium feedback v* with the continuum polling
  rule as a controller in the simulator, over seeded episodes with common random numbers, and
  write the same evaluation folder as ``train-rl`` (``episodes.csv``, ``summary.json``, …).
- ``report [EXPERIMENT.toml ...] --budget tiny|small|file``: run or resume the experiments and
  write Markdown reports with figures and tables (see compare.report).
- ``seeds PLAN.toml --out DIR [--budget NAME]``: every method of a plan over training seeds,
  evaluated on the same common-random-number episodes: IQM and bootstrap CIs, probability of
  improvement, paired CIs, a marl-eval JSON (see compare.seeds).
- ``claims DIR [DIR ...]``: every claim of the paper tested over the runs of experiment folders
  (seeds folders and sweeps), with a verdict and a CI each (see compare.claims,
  compare.claims_cli, compare.records).
- ``figures DIR [DIR ...]``: the paper's Fig. 3a, 3b and 4 over training seeds from seeds
  folders and sweeps at several scenarios (see compare.seed_figures_cli).
- ``density --solution DIR --policy NAME``: bin the UAV positions of a policy run in the
  simulator on the PDE's grid and compare them with m(x, t): L1 and Wasserstein-1 over time,
  heat maps side by side, a one-line verdict.
- ``certify --solution DIR``: ε-Nash certificates for finite swarms, one UAV deviating from
  the MFG policy (see compare.certify, compare.certify_run).

The scenario is the one the solution was computed for (its ``config.toml``); ``--set`` may
restate its values but a value that changes the solved model (any scenario or ``solver.*``
key) is refused, naming the field and both values; ``seed``/``--seed`` is the run's seed and
``heuristics.*`` applies where a heuristic runs. A solution and a scenario that do not
describe the same system (area, sensors, horizon, grid) are refused with a message naming
both.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from compare import shard_eval
from compare.certify_run import add_certify_parser, cmd_certify
from compare.claims_cli import add_claims_parser, cmd_claims
from compare.consistency import pde_average_aoi
from compare.density import empirical_density
from compare.metrics import distances_over_time, sampling_floor
from compare.plots import plot_density_distances, plot_heatmaps
from compare.report import add_report_parser, cmd_report
from compare.seed_figures_cli import add_figures_parser, cmd_figures
from compare.seeds import add_seeds_parser, cmd_seeds
from mfg.runs.commandline import Parser, add_renamed_option, run_command
from mfg.runs.config import (
    UserInputError,
    first_difference,
    to_mapping,
)
from mfg.runs.progress import progress, say
from mfg.runs.results import check_out_dir, results_dir, set_command, write_json, write_text
from mfg.solution_file import SolutionOptions, check_matches
from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.eval_files import print_evaluation, write_evaluation
from rl.evaluate import evaluate
from rl.memory import check_evaluation_memory
from rl.methods import HEURISTICS, make_heuristic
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
    load_solution_scenario,
    pick_horizon,
    polling_rule,
    solved_controller,
    with_value,
)

PROG = "mfaoi-compare"


def _common(p: argparse.ArgumentParser) -> None:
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
    _common(ev)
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


# ``density --budget NAME``: the seeded episodes whose UAVs make the empirical density (the
# rest of the run, the exact W1 per slot, does not depend on them)
DENSITY_BUDGETS = {"full": 200, "quick": 50}


def add_density_parser(sub) -> None:
    """Add ``mfaoi-compare density`` to the subcommands."""
    de = sub.add_parser(
        "density", help="a policy's UAV density against the PDE's m(x, t)",
        description="Run a policy (mfg, a heuristic, or a train-rl folder's trained learner)"
        " in the solution's scenario, bin its UAV positions on the PDE's grid slot by slot and"
        " compare them with the solved density m(x, t): L1 and Wasserstein-1 over time beside"
        " the distance that sampling alone leaves, heat maps side by side, and a one-line"
        " verdict (density_distance.csv|png, density_heatmaps.png, density.npz,"
        " summary.json).")
    _common(de)
    de.add_argument("--policy", default="mfg", metavar="NAME|RUN_DIR",
                    help="controller run in the simulator: mfg (default), a heuristic ("
                         + ", ".join(HEURISTICS) + "), or a train-rl results folder of a"
                         " trained learner (its policy.pt)")
    de.add_argument("--budget", choices=tuple(DENSITY_BUDGETS), default="full",
                    help="full (the default: 200 episodes) or quick (50 episodes, the same"
                         " figures and verdict at a higher sampling floor: well under a"
                         " minute); --eval-episodes wins over it")
    add_renamed_option(de, "--eval-episodes", "--episodes", type=int, default=None,
                       help="seeded episodes whose UAVs make the empirical density (the"
                            " budget's: 200, quick 50)")


Subcommand = tuple[Callable[[Any], None], Callable[[argparse.Namespace], int]]


def subcommands() -> dict[str, Subcommand]:
    """Every subcommand by name: the function that adds its parser and the one that runs it,
    in the order ``--help`` lists them."""
    return {"evaluate-mfg": (add_evaluate_mfg_parser, cmd_evaluate_mfg),
            "density": (add_density_parser, cmd_density),
            "evaluate-sharded": (shard_eval.add_parser, shard_eval.cmd_evaluate_sharded),
            "report": (add_report_parser, cmd_report),
            "seeds": (add_seeds_parser, cmd_seeds),
            "claims": (add_claims_parser, cmd_claims),
            "figures": (add_figures_parser, cmd_figures),
            "certify": (add_certify_parser, cmd_certify)}


def build_parser() -> Parser:
    """The ``mfaoi-compare`` argument parser and its subcommands."""
    p = Parser(prog=PROG, description=__doc__.split("\n\n")[0],
               formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)
    for add_parser, _ in subcommands().values():
        add_parser(sub)
    return p


def _positive(name: str, value: int) -> None:
    if value < 1:
        raise UserInputError(f"{name} = {value} is out of range: allowed [1, inf]")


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
    check_evaluation_memory(scenario, args.eval_episodes, f"{PROG} evaluate-mfg")
    # the expected-age rule weighs as the solver did: (a_j p_link)^(1/tau)
    args.polling = polling_rule(parts["solver"].polling, args.polling)
    auto = args.lookahead_horizon == "auto"
    given = args.lookahead_horizon not in (None, "auto")
    lookahead = Lookahead(horizon=args.lookahead_horizon if given else DEFAULT_HORIZON)
    if args.motion == "lookahead":
        sol = with_value(args.solution, sol)
        if auto and args.polling == ASSIGNMENT_RULE:  # (MFGPolicy refuses the other rules)
            lookahead = Lookahead(horizon=pick_horizon(sol, scenario, scenario.seed))
    policy = MFGPolicy(sol, polling=args.polling,
                       temperature=parts["solver"].polling_temperature, motion=args.motion,
                       lookahead=lookahead, weight=parts["heuristics"].matching_weight)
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
                         solution=str(Path(args.solution).resolve()),
                         pde_average_aoi=pde, wall_time_s=time.perf_counter() - start)
    print_evaluation("mfg", res, args.out)
    print(f"mfg: the PDE's own prediction ({parts['solver'].polling} polling model) is {pde:.3f} s")
    return 0


def verdict(l1: np.ndarray, w1: np.ndarray, floor_l1: np.ndarray, floor_w1: np.ndarray,
            length: float, policy: str) -> str:
    """One line with the numbers: how far the simulated density is from the PDE's, beside the
    distance that sampling alone would leave with as many UAV positions."""
    close = ("consistent with the PDE" if w1.mean() <= 1.1 * floor_w1.mean()
             else "differs from the PDE")
    return (f"{policy} {close}: W1 mean {w1.mean():.1f} m (max {w1.max():.1f} m) against a"
            f" sampling floor of {floor_w1.mean():.1f} m; L1 mean {l1.mean():.3f} against"
            f" {floor_l1.mean():.3f} (L1 is at most 2); consistent means W1 within 10% of the"
            " floor")


def density_policy(args: argparse.Namespace, sol, scenario: Scenario, parts: dict):
    """The controller ``--policy`` names: the MFG feedback, a heuristic, or the learner
    trained in a ``train-rl`` folder. A learner trained on another scenario is refused,
    naming the first setting that differs: its density would not be the one the PDE
    predicts for this solution's scenario."""
    if args.policy == "mfg":  # polls by its own model's rule (the matching model's assignment)
        return solved_controller(sol, parts["solver"], parts["heuristics"].matching_weight)
    if args.policy in HEURISTICS:
        return make_heuristic(args.policy, parts["heuristics"])
    folder = Path(args.policy)
    if not folder.is_dir():
        raise UserInputError(f"--policy {args.policy!r} is neither mfg, a heuristic ("
                             f"{', '.join(HEURISTICS)}) nor a train-rl results folder")
    from rl.learned import load_policy

    policy, trained = load_policy(folder)
    differs = first_difference(scenario, trained)
    if differs:
        key, value, theirs = differs
        raise UserInputError(f"--policy {args.policy!r} was trained with {key} ="
                             f" {theirs!r}, the solution's scenario has {key} ="
                             f" {value!r}: train on the solution's scenario")
    return policy


def cmd_density(args: argparse.Namespace) -> int:
    """``density``: a policy's empirical UAV density against the PDE's m(x, t) over time (L1 and
    W1 beside their sampling floors), heat maps and a verdict, into a results folder."""
    if args.eval_episodes is None:
        args.eval_episodes = DENSITY_BUDGETS[args.budget]
    _positive("--eval-episodes", args.eval_episodes)
    check_out_dir(args.out, args.overwrite, {"--solution": args.solution})
    sol, scenario, parts = load_solution_scenario(solution_options(args), args.command,
                                                  uses_heuristics=args.policy in HEURISTICS)
    check_evaluation_memory(scenario, args.eval_episodes, f"{PROG} density")
    policy = density_policy(args, sol, scenario, parts)
    label = policy.name if args.policy not in ("mfg", *HEURISTICS) else args.policy
    check_matches(sol, SwarmCore(scenario, 1))  # for every policy, not only the MFG's
    n = len(sol.x)
    per_slot = (len(sol.t) - 1) // scenario.episode_slots
    show = not args.no_progress
    with progress(args.eval_episodes, f"density {label}", enabled=show, prog=PROG) as bar:
        sim, res = empirical_density(policy, scenario, n, args.eval_episodes, scenario.seed,
                                     progress=bar.update)
    pde = sol.m[::per_slot]
    samples = args.eval_episodes * scenario.num_uavs
    # Exact W1 per slot, of the swarm and of the sampling floor: the ~20 s after the episodes.
    with progress(2 * len(pde), "density: W1 to the PDE, swarm and sampling floor",
                  unit="slots", enabled=show, prog=PROG) as bar:
        l1, w1 = distances_over_time(sim, pde, scenario.area, bar.update)
        floor_l1, floor_w1 = sampling_floor(pde, samples, scenario.area,
                                            np.random.default_rng(scenario.seed), bar.update)
    if show:
        say(PROG, f"density: writing the figures and tables into {args.out}")
    line = verdict(l1, w1, floor_l1, floor_w1, scenario.area, label)
    config = {**to_mapping(scenario), **{k: to_mapping(v) for k, v in parts.items()}}
    with results_dir(args.out, overwrite=args.overwrite, config=config, seed=scenario.seed,
                     inputs={"--solution": args.solution}) as stage:
        t = np.arange(len(l1)) * scenario.slot
        rows = "\n".join(f"{a:g},{b:.6f},{c:.4f},{d:.6f},{e:.4f}" for a, b, c, d, e in
                         zip(t, l1, w1, floor_l1, floor_w1, strict=True))
        write_text(stage / "density_distance.csv",
                   "t_s,l1,w1_m,l1_sampling_floor,w1_sampling_floor_m\n" + rows + "\n")
        np.savez_compressed(stage / "density.npz", t=t, sim=sim, pde=pde)
        plot_density_distances(stage / "density_distance.png", t, l1, w1, label,
                               floor_l1, floor_w1)
        plot_heatmaps(stage / "density_heatmaps.png", sim, pde, scenario, sol.sensors,
                      label)
        write_json(stage / "summary.json", {
            "policy": label, "policy_arg": args.policy, "episodes": args.eval_episodes,
            "grid_n": n,
            "samples_per_slot": samples, "l1": l1, "w1_m": w1, "l1_mean": l1.mean(),
            "w1_mean_m": w1.mean(), "l1_sampling_floor_mean": floor_l1.mean(),
            "w1_sampling_floor_mean_m": floor_w1.mean(),
            "avg_aoi_mean": res.mean, "avg_aoi_ci95": res.ci95, "verdict": line})
    print(line)
    return 0


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    set_command(f"{PROG} {args.command}")  # each subcommand's folders are its own
    _, run = subcommands()[args.command]
    return run(args)


def main(argv: Sequence[str] | None = None) -> int:
    """The ``mfaoi-compare`` entry point: exit 0, 2 on bad input (one line, nothing written), 130
    when interrupted."""
    return run_command(_main, PROG, argv)


if __name__ == "__main__":
    sys.exit(main())
