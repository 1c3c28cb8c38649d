"""Planning: an experiment's cells as :class:`Job` objects, each with the command
templates its steps record (:func:`compare.engine.cell_runs.cell_commands`) and the CPUs/GPUs
it declares."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from compare.engine.cell_runs import cell_commands
from compare.experiments import CELL_PLACEHOLDER, Budget, Cell, Experiment
from rl.methods import METHODS, Kind

PYTHON_PLACEHOLDER = "{python}"


@dataclass(frozen=True)
class Job:
    """One cell with the command templates that produce its folder and the resources it needs.

    Commands hold ``{cell}`` (the folder) and ``{python}`` (the interpreter of whichever machine
    runs them), so the same cell spec means the same commands on every node.
    """

    cell: Cell
    budget: Budget
    commands: tuple[tuple[str, ...], ...]
    num_cpus: float = 1.0
    num_gpus: float = 0.0

    @property
    def key(self) -> str:
        """The cell's folder name."""
        return self.cell.key

    def spec(self) -> dict[str, Any]:
        """The cell as plain data (key, experiment, method, settings, seed), recorded in its
        marker."""
        c = self.cell
        return {"key": c.key, "experiment": c.experiment, "method": c.method,
                "settings": dict(c.settings), "seed": c.seed}


def plan(experiment: Experiment, budget: Budget, cpus: float = 1.0, gpus: float = 0.0,
         ) -> list[Job]:
    """Every cell of the experiment as a job; heuristics never get a GPU (they use none)."""
    jobs = []
    for cell in experiment.cells():
        commands = tuple(tuple(_portable(argv)) for argv in cell_commands(cell, budget))
        heuristic = METHODS[cell.method].kind is Kind.HEURISTIC  # no network: no GPU
        jobs.append(Job(cell, budget, commands, cpus, 0.0 if heuristic else gpus))
    return jobs


def _portable(argv: list[str]) -> list[str]:
    return [PYTHON_PLACEHOLDER if i == 0 and a == sys.executable else a
            for i, a in enumerate(argv)]


def concrete(template: Sequence[str], folder: Path, python: str) -> list[str]:
    """A command template with ``{python}`` and ``{cell}`` replaced by this machine's interpreter
    and the cell's folder."""
    return [python if a == PYTHON_PLACEHOLDER else a.replace(CELL_PLACEHOLDER, str(folder))
            for a in template]
