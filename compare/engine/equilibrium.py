"""The MFG equilibrium as an experiment's cells need it: solved in this process (no
``solve-mfg`` command line, no ``--set`` strings), kept in memory by its settings, so that
every cell of a worker that asks for the same (scenario, solver, mode) gets the one solve, and
written as a ``solve-mfg`` results folder (``config.toml``, ``solution.npz``) that the readers
of solutions (:func:`mfg.solution_file.load_solution`, ``solved_config``) take as they take the
command's.

The solve is the command's: the same configs (the grid resolved where ``solver.n = 0``, as
:func:`mfg.solve_run.load_configs` does), the same size check and the same solver, so its arrays are
the command's to the last bit.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

from mfg.runs.config import from_mapping, to_mapping
from mfg.solver_config import SolverConfig
from mfg.system.scenario import Scenario

CACHED_SOLVES = 8  # distinct settings kept in memory per process (a solve is a few MB)


def configs(scenario: dict[str, Any], solver: dict[str, Any]) -> tuple[Scenario, SolverConfig]:
    """The typed configs of plain settings (``solver`` without its ``solver.`` prefix), the
    grid resolved as ``solve-mfg`` resolves it; bad values are one-line errors."""
    from mfg.nash import resolve_grid

    typed = from_mapping(Scenario, scenario)
    return typed, resolve_grid(typed, from_mapping(SolverConfig, solver))


@functools.lru_cache(maxsize=CACHED_SOLVES)
def solved(scenario: Scenario, solver: SolverConfig, mode: str = "nash"):
    """The equilibrium's arrays (:class:`mfg.solution_file.SavedSolution`) of these settings,
    solved once per process."""
    from mfg.modes import saved_solution, solve
    from mfg.nash import make_problem
    from mfg.solve_run import check_solve_size

    check_solve_size(scenario, solver)
    problem = make_problem(scenario, solver)
    return saved_solution(problem, solve(problem, mode))


def solve_into(folder: Path, scenario: Scenario, solver: SolverConfig, mode: str = "nash"
               ) -> None:
    """Write the equilibrium of these settings into ``folder`` as a results folder of its
    own (its provenance and ``solution.npz``), in place only once complete."""
    from mfg.runs.results import results_dir
    from mfg.solution_file import SOLUTION_FILE, save_solution

    config = {**to_mapping(scenario), "solver": to_mapping(solver)}
    saved = solved(scenario, solver, mode)
    with results_dir(folder, overwrite=True, config=config, seed=scenario.seed,
                     command=["compare.engine.equilibrium.solve_into", mode]) as stage:
        save_solution(stage / SOLUTION_FILE, saved, config)
