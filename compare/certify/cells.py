"""One certify cell, made from the run's own settings (``run.json``: the solution, the
``--set`` pairs, the seed and the budget), resolved as the command resolved them
(:func:`resolve`), whichever process makes it (this one, the engine's child command ``python -m
compare.cell certify``, a Ray task): its equilibrium solved in process (the given solution
serves its own cell), then every deviation certified, each one run of the run API
(:func:`compare.certify.certificates.certify_cell`). The grid that schedules the cells is
:mod:`compare.certify.grid`."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from compare.certify.certificates import (
    CertifyConfig,
    budget_config,
    cell_scenario,
    certify_cell,
    solve_equilibrium,
)
from mfg.runs.config import UserInputError, from_mapping, parse_overrides, to_mapping
from mfg.solution_file import SavedSolution, SolutionOptions
from mfg.solver_config import SolverConfig
from mfg.system.scenario import Scenario
from rl.deviation_learner import check_learner
from rl.heuristics import HeuristicConfig
from rl.run_api import Flight, flown_solution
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


@dataclass(frozen=True)
class CertifyRun:
    """A certify run as resolved from its settings: the given solution and its scenario, the
    solver settings it was solved with, the MFG controller's matching-rule keys
    (``heuristics.*`` of :data:`rl.mfg_policy.CONTROLLER_KEYS`), the ``[certify]`` and the
    best-response learner's ``[ppo]`` settings."""

    solution: SavedSolution
    scenario: Scenario
    solver: SolverConfig
    heuristics: HeuristicConfig
    certify: CertifyConfig
    learner: PPOConfig

    def flight(self, solution: SavedSolution) -> Flight:
        """How the field flies ``solution`` (this run's, or a cell's solved again with the same
        solver settings): its model's rule and the run's matching-rule keys."""
        h = self.heuristics
        return Flight(solution, self.solver, weight=h.matching_weight,
                      link_tolerance=h.link_tolerance, sparse_pairs=h.sparse_pairs)

    def settings(self) -> dict[str, Any]:
        """The resolved settings (the run's ``config.toml``); ``[heuristics]`` only where its
        keys are not the defaults (as the runs before they reached the field recorded)."""
        extra = ({} if self.heuristics == HeuristicConfig() else
                 {"heuristics": to_mapping(self.heuristics)})
        return {**to_mapping(self.scenario), "solver": to_mapping(self.solver),
                "certify": to_mapping(self.certify), "ppo": to_mapping(self.learner), **extra}


def resolve(solution: str | Path, pairs: Sequence[str], seed: int | None, budget: str
            ) -> CertifyRun:
    """A run's settings from its solution, ``--set`` pairs, seed and budget (one-line errors)."""
    scenario_pairs, tables = split_overrides(pairs)
    sol, scenario, parts = flown_solution(
        SolutionOptions(solution, tuple(scenario_pairs), seed), "certify")
    cfg = budget_config(budget, tables["certify"])
    learner = from_mapping(PPOConfig, tables["ppo"], prefix="ppo.")
    learner.check_scenario(scenario.episode_slots)
    check_learner(learner)
    cfg.deviation_list(parts["solver"].polling)  # a deviation of the other model: refused
    return CertifyRun(sol, scenario, parts["solver"], parts["heuristics"], cfg, learner)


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
    resolved = resolve(solution, run["overrides"], run["seed"], run.get("budget", "full"))
    sol, scenario = resolved.solution, resolved.scenario
    sc = cell_scenario(scenario, size, layout)
    t0 = time.perf_counter()
    if sc == scenario and same_sensors(sol, sc):  # the given solution's own cell
        cell_sol, solved = sol, {"given": True}
    else:
        cell_sol, solved = solve_equilibrium(sc, resolved.solver)
    solved["solve_s"] = time.perf_counter() - t0
    cell = certify_cell(resolved.flight(cell_sol), sc, resolved.certify, resolved.learner, say)
    cell["solution"] = solved
    return cell
