"""What ``solve-mfg`` computes, as library calls: a solve in one mode (``nash`` or
``cooperative``) with its summary entry, the choice of the cooperative check (the CasADi NLP
of paper eq. 14 where it is small enough), and the hovering baseline every mode is compared
with. The command line (:mod:`mfg.cli`) adds the progress bar, the messages and the files.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from mfg.nash import Problem, Solution, policy_flow, social_metrics, solve_nash
from mfg.solution_file import SavedSolution
from mfg.solver_config import SOLVE_MODES

MODES = SOLVE_MODES  # defined with the solver settings: solve-mfg --help reads it there


def solve(problem: Problem, mode: str, on_iteration: Callable[[dict], None] | None = None,
          start: Solution | None = None) -> Solution:
    """The Nash equilibrium, or the cooperative optimum by its optimality system, starting
    from ``start``'s flow (the Nash one) when given."""
    if mode == "nash":
        return solve_nash(problem, on_iteration)
    from mfg.cooperative import solve_cooperative_optimality
    return solve_cooperative_optimality(problem, on_iteration,
                                        start.flow if start is not None else None)


def saved_solution(problem: Problem, sol: Solution) -> SavedSolution:
    """A solve as the arrays of its solution file (:mod:`mfg.solution_file`): what
    ``solve-mfg`` writes, and what a reader of the file gets from a solve in process."""
    g = problem.grid
    return SavedSolution(x=g.centres_1d, y=g.centres_1d, t=problem.times, m=sol.flow.m,
                         vx=sol.vx, vy=sol.vy, aoi=sol.aoi, sensors=problem.ages.sensors,
                         u=sol.u, sensor_class=getattr(problem.ages, "members", None))


def sensor_model_entry(problem: Problem) -> dict[str, Any]:
    """``summary.json``'s record of the sensors' form: ``sensors`` (one histogram or age per
    sensor) or ``classes`` (mfg/sensor_classes.py) with its class grid and class count, and
    the matching program's assignment grid."""
    ages = problem.ages
    form = getattr(ages, "form", "sensors")
    entry: dict[str, Any] = {"form": form, "sensors": int(ages.num_sensors),
             "columns": int(getattr(ages, "num_classes", ages.num_sensors))}
    if form == "classes":
        entry["class_n"] = ages.class_n
        entry["class_cell_m"] = problem.scenario.area / ages.class_n
    blocks = getattr(ages, "blocks", None)  # the assignment program's grid (matching)
    if blocks:
        entry["assignment_n"] = blocks
        entry["assignment_block_m"] = problem.scenario.area / blocks
    return entry


def summary_entry(sol: Solution) -> dict[str, Any]:
    """A solve's entry of ``summary.json``: convergence, the histories of exploitability and
    residuals, mass and positivity, time, and the solution's metrics."""
    hist = sol.history
    return {
        "converged": sol.converged,
        "message": sol.message,
        "iterations": sol.iterations,
        "exploitability_history": [r["exploitability"] for r in hist],
        "final_exploitability": sol.exploitability,
        "last_iterate_exploitability": hist[-1]["exploitability"],
        "relative_exploitability": hist[-1]["relative_exploitability"],
        "fpk_residual_history": [r["fpk_residual"] for r in hist],
        "hjb_residual_history": [r["hjb_residual"] for r in hist],
        "max_mass_error": max(r["mass_error"] for r in hist),
        "min_density": min(min(r["min_density"] for r in hist), float(sol.flow.m.min())),
        "solve_time_s": hist[-1]["wall_time_s"],
        "history": hist,  # every iteration: exploitability, residuals, mass, times
        **sol.metrics,
    }


def uses_nlp_check(problem: Problem) -> bool:
    """Whether a cooperative solve is checked against the direct NLP of paper eq. 14:
    ``solver.cooperative = "nlp"``, or ``"auto"`` on a problem small enough for it (grid,
    slots, one PDE step per slot)."""
    cfg = problem.config
    return cfg.cooperative == "nlp" or (
        cfg.cooperative == "auto" and cfg.n <= cfg.nlp_max_n
        and problem.scenario.episode_slots <= cfg.nlp_max_slots and problem.substeps == 1
        and problem.transport.nlp)


def nlp_check(problem: Problem, sol: Solution) -> dict[str, Any]:
    """The direct NLP started from the cooperative solution: its metrics and time."""
    from mfg.cooperative import solve_cooperative_nlp
    t0 = time.perf_counter()
    metrics, _, _ = solve_cooperative_nlp(problem, sol)
    return {**metrics, "time_s": time.perf_counter() - t0}


def hovering_baseline(problem: Problem) -> tuple[dict[str, Any], np.ndarray]:
    """(metrics, ages (steps + 1, J)) of UAVs that stay where they start: the zero velocity
    field's flow and the sensors' expected ages under it."""
    zero = np.zeros((problem.steps, problem.config.n, problem.config.n))
    flow = policy_flow(problem, zero, zero)
    aoi = problem.ages.forward(flow.rho.reshape(problem.steps, -1), problem.a0, problem.dt)
    return social_metrics(problem, flow, aoi), problem.ages.sensor_ages(aoi)
