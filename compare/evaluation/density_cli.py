"""``mfaoi-compare density --solution DIR --policy NAME``: bin the UAV positions of a policy
run in the simulator on the PDE's grid and compare them with m(x, t): L1 and Wasserstein-1 over
time beside the distance that sampling alone leaves, heat maps side by side, a one-line
verdict."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from compare.evaluation.density import empirical_density
from compare.evaluation.evaluate_cli import add_solution_options, solution_options
from compare.evaluation.metrics import distances_over_time, sampling_floor
from compare.evaluation.mfg_flight import PROG
from compare.plots import plot_density_distances, plot_heatmaps
from mfg.runs.commandline import add_renamed_option
from mfg.runs.config import UserInputError, first_difference, to_mapping
from mfg.runs.progress import progress, say
from mfg.runs.results import check_out_dir, results_dir, write_json, write_text
from mfg.solution_file import check_matches
from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.memory import check_evaluation_memory
from rl.methods import HEURISTICS, make_heuristic
from rl.mfg_policy import solved_controller
from rl.run_api import flown_solution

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
    add_solution_options(de)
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


def _positive(name: str, value: int) -> None:
    if value < 1:
        raise UserInputError(f"{name} = {value} is out of range: allowed [1, inf]")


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
    sol, scenario, parts = flown_solution(solution_options(args), args.command,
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
