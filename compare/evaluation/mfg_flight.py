"""``evaluate-mfg`` as a library call: :func:`evaluate_mfg` flies a solved equilibrium's feedback
v* in the simulator through the one run API (:func:`rl.run_api.run`, method ``mfg``), with the
polling rule and motion of its :class:`FlightOptions`, and writes the same evaluation folder as
``train-rl`` (``episodes.csv``, ``summary.json`` with the PDE's own prediction beside it, ...).

The command (:mod:`compare.evaluation.evaluate_cli`) and a grid cell's worker
(:mod:`compare.engine.cell_runs`) both call it.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

from compare.evaluation.consistency import pde_average_aoi
from mfg.runs.config import UserInputError, to_mapping
from mfg.runs.results import check_out_dir, results_dir
from mfg.solution_file import SolutionOptions
from rl.eval_files import print_evaluation, write_evaluation
from rl.memory import check_evaluation_memory
from rl.mfg_motion import DEFAULT_HORIZON, Lookahead
from rl.mfg_policy import (
    ASSIGNMENT_RULE,
    controller_pairs,
    pick_horizon,
    polling_rule,
    with_value,
)
from rl.run_api import Budget, Flight, Inputs, flown_solution, run
from rl.sparse_assignment import assignment_summary

COMMAND = "evaluate-mfg"
PROG = "mfaoi-compare"


@dataclass(frozen=True)
class FlightOptions:
    """The options of an ``evaluate-mfg`` run: the solution (and its ``--set`` / ``--seed``),
    the episodes, the polling rule (None: the model's own), the motion and its horizon (an
    integer, ``auto``, or None: the default), the results folder."""

    solution: SolutionOptions
    out: str | Path  # as given: "" is refused as empty, not taken for "."
    eval_episodes: int = 100
    polling: str | None = None
    motion: str = "feedback"
    lookahead_horizon: int | str | None = None
    overwrite: bool = False


def check_flight_options(opts: FlightOptions) -> None:
    """The counts and the switches that act only together, refused before any file."""
    if opts.eval_episodes < 2:  # a confidence interval needs two episodes
        raise UserInputError(
            f"--eval-episodes = {opts.eval_episodes} is out of range: allowed [2, inf]")
    if opts.lookahead_horizon is not None and opts.motion != "lookahead":
        raise UserInputError(f"--lookahead-horizon {opts.lookahead_horizon} does nothing here:"
                             " it acts only with --motion lookahead")


def evaluate_mfg(opts: FlightOptions) -> int:
    """Fly the solved equilibrium feedback with the chosen polling rule, evaluate it with common
    random numbers and write the results folder (the module doc)."""
    check_flight_options(opts)
    given = {"--solution": opts.solution.solution}
    check_out_dir(opts.out, opts.overwrite, given)
    sol, scenario, parts = flown_solution(opts.solution, COMMAND)
    solver, heuristics = parts["solver"], parts["heuristics"]
    sparse = {"link_tolerance": heuristics.link_tolerance,
              "sparse_pairs": heuristics.sparse_pairs}
    # the expected-age rule weighs as the solver did: (a_j p_link)^(1/tau)
    polling = polling_rule(solver.polling, opts.polling)
    check_evaluation_memory(scenario, opts.eval_episodes, f"{PROG} {COMMAND}",
                            pairs_per_uav=controller_pairs(polling, scenario, **sparse))
    auto = opts.lookahead_horizon == "auto"
    horizon = opts.lookahead_horizon if opts.lookahead_horizon not in (None, "auto") else None
    lookahead = Lookahead(horizon=DEFAULT_HORIZON if horizon is None else horizon)
    if opts.motion == "lookahead":
        sol = with_value(opts.solution.solution, sol)
        if auto and polling == ASSIGNMENT_RULE:  # (MFGPolicy refuses the other rules)
            lookahead = Lookahead(horizon=pick_horizon(sol, scenario, scenario.seed))
    flight = Flight(sol, solver, polling, opts.motion, lookahead, heuristics.matching_weight,
                    **sparse)
    motion = ({"motion": opts.motion} if opts.motion == "feedback" else
              {"motion": opts.motion, "lookahead_horizon": lookahead.horizon,
               "lookahead_horizon_picked": auto})
    start = time.perf_counter()
    record = run("mfg", scenario, Budget(eval_episodes=opts.eval_episodes), scenario.seed,
                 inputs=Inputs(flight=flight))  # the evaluation checks the match
    pde = pde_average_aoi(sol, scenario.episode_slots)
    config = {**to_mapping(scenario), **{k: to_mapping(v) for k, v in parts.items()}}
    with results_dir(opts.out, overwrite=opts.overwrite, config=config, seed=scenario.seed,
                     inputs=given) as stage:
        summary = write_evaluation(
            stage, record.result, scenario, "mfg", polling=polling, **motion,
            **(assignment_summary(record.policy, scenario) if polling == ASSIGNMENT_RULE
               else {}),
            solution=str(Path(opts.solution.solution).resolve()), pde_average_aoi=pde,
            wall_time_s=time.perf_counter() - start)
    print_evaluation("mfg", record.result, opts.out)
    print(f"mfg: the PDE's own prediction ({solver.polling} polling model) is {pde:.3f} s")
    unconverged = solve_message(Path(opts.solution.solution))
    if unconverged is not None:
        print(f"mfg: note: the solution flown did not converge ({unconverged}): its controller"
              " is not an equilibrium's, and its prediction not the equilibrium's either")
    bound = summary["bound_avg_aoi_mean"]  # None where the evaluation is too large for it
    if bound is not None and pde < bound:
        print(below_bound(pde, bound))
    elif (miss := prediction_miss(pde, record.result.mean, record.result.ci95)) is not None:
        print(miss)
    return 0


def solve_message(folder: Path) -> str | None:
    """The message of the solve that wrote ``folder``'s ``solution.npz`` (its first mode, in
    ``summary.json``) where it did not converge; None where it did or where no summary says
    (a solution written by a library call)."""
    try:
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
        first = summary["results"][summary["mode"] if summary["mode"] != "both" else "nash"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return None if first.get("converged", True) else str(first.get("message", "not converged"))


PREDICTION_MISS = 0.10  # a prediction this far (of the swarm's score) beyond its CI is said


def prediction_miss(pde: float, swarm: float, ci95: float) -> str | None:
    """The line said where the PDE's prediction lies more than :data:`PREDICTION_MISS` of the
    swarm's score outside the swarm's 95% CI (measured: 46% below under position noise
    sigma = 1000, 25% below from a corner depot), else None."""
    gap = pde - swarm
    if abs(gap) - ci95 <= PREDICTION_MISS * swarm:
        return None
    return (f"mfg: note: the PDE's prediction {pde:.3f} s is {abs(gap) / swarm:.0%}"
            f" {'below' if gap < 0 else 'above'} what the swarm flying its controller scores on"
            f" these episodes ({swarm:.3f} ± {ci95:.3f} s): the mean-field model leaves out"
            " something that matters here (docs/mfg.md, 'When the prediction misses the"
            " swarm')")


def below_bound(pde: float, bound: float) -> str:
    """The line said where the PDE's prediction lies below the lower bound of every policy on
    the evaluation's episodes (rl/bound.py): no policy of the simulated swarm can score it
    (at I = J = 1: 1.566 s against a bound of 2.956 s and the controller's 4.591)."""
    return (f"mfg: note: the PDE's prediction {pde:.3f} s lies below the lower bound of every"
            f" policy on these episodes ({bound:.3f} s, rl/bound.py): no policy of this swarm"
            " can score it; read it as the mean-field limit (exact for many UAVs and sensors),"
            " not as this swarm's score")
