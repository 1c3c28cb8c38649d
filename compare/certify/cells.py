"""One certify cell, made from the run's own settings (``run.json``: the solution, the
``--set`` pairs, the seed and the budget), resolved as the command resolved them
(:func:`resolve`), whichever process makes it (this one, the engine's child command ``python -m
compare.cell certify``, a Ray task): its equilibrium solved in process (the given solution
serves its own cell), then every deviation certified
(:func:`compare.certify.certificates.certify_cell`). The grid that schedules the cells is
:mod:`compare.certify.grid`."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from compare.certify.certificates import (
    budget_config,
    cell_scenario,
    certify_cell,
    check_learner,
    solve_equilibrium,
)
from mfg.runs.config import UserInputError, from_mapping, parse_overrides
from mfg.solution_file import SolutionOptions
from rl.run_api import flown_solution
from rl.train_config import PPOConfig

Say = Callable[[str], None]

OWN_SECTIONS = ("certify", "ppo")
CELLS = "cells"


def split_overrides(pairs: Sequence[str]) -> tuple[list[str], dict[str, Any]]:
    """(--set pairs for the solution's scenario, {certify: ..., ppo: ...} tables)."""
    scenario, own = [], []
    for pair in pairs:
        (own if pair.split("=", 1)[0].strip().split(".")[0] in OWN_SECTIONS else
         scenario).append(pair)
    tables = parse_overrides(own)
    for name in OWN_SECTIONS:
        if not isinstance(tables.get(name, {}), dict):
            raise UserInputError(f"--set {name} needs a key: --set {name}.KEY=VALUE")
    return scenario, {name: tables.get(name, {}) for name in OWN_SECTIONS}


def resolve(solution: str | Path, pairs: Sequence[str], seed: int | None, budget: str):
    """(solution, scenario, solver, certify config, learner config) of a run."""
    scenario_pairs, tables = split_overrides(pairs)
    sol, scenario, parts = flown_solution(
        SolutionOptions(solution, tuple(scenario_pairs), seed), "certify")
    cfg = budget_config(budget, tables["certify"])
    learner = from_mapping(PPOConfig, tables["ppo"], prefix="ppo.")
    learner.check_scenario(scenario.episode_slots)
    check_learner(learner)
    cfg.deviation_list(parts["solver"].polling)  # a deviation of the other model: refused
    return sol, scenario, parts["solver"], cfg, learner


def cell_path(work: Path, layout: str, size: int) -> Path:
    """Where a finished cell's record lies in the run's folder."""
    return work / CELLS / f"{layout}_I{size}.json"


def same_sensors(sol, scenario) -> bool:
    """Whether the solution was solved on this scenario's sensors (another seed moves them)."""
    from rl.core import SwarmCore

    sensors = SwarmCore(scenario, 1).sensors
    return sol.sensors.shape == sensors.shape and bool(np.allclose(sol.sensors, sensors))


def make_cell(run: dict[str, Any], solution: Path, layout: str, size: int,
              say: Say | None = None) -> dict[str, Any]:
    """One cell's record from the run's settings (``run.json``) and its solution folder."""
    sol, scenario, solver, cfg, learner = resolve(solution, run["overrides"], run["seed"],
                                                  run.get("budget", "full"))
    sc = cell_scenario(scenario, size, layout)
    t0 = time.perf_counter()
    if sc == scenario and same_sensors(sol, sc):  # the given solution's own cell
        cell_sol, solved = sol, {"given": True}
    else:
        cell_sol, solved = solve_equilibrium(sc, solver)
    solved["solve_s"] = time.perf_counter() - t0
    cell = certify_cell(cell_sol, sc, cfg, learner, solver.motion_cost, say,
                        model=solver.polling)
    cell["solution"] = solved
    return cell
