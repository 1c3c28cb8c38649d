"""What a grid cell runs: its steps, each a library call through the one run API in the
worker's own process (no command line parsed, no ``--set`` string), and the command line each
step records (:func:`cell_commands`: the cell's marker lists them, users copy them, and a
finished cell counts as finished only for the same commands).

A cell of a heuristic or a learner is one ``train-rl`` run (:func:`rl.heuristic_run.
evaluate_heuristic`, :func:`rl.train_command.train_learner`); the MFG method's is ``solve-mfg``
(:func:`mfg.solve_run.solve_mfg`) then ``evaluate-mfg``
(:func:`compare.evaluation.mfg_flight.evaluate_mfg`); a figure that draws a simulation adds
its record (:mod:`compare.evaluation.page_records`). Each step gets the cell's settings typed,
as its experiment file gives them, and writes what its command writes, to the byte (its
``command.json`` records the step's command line).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from compare.experiments import CELL_PLACEHOLDER, Budget, Cell, fmt
from mfg.polling_models import polling_model
from mfg.runs.results import set_command
from mfg.solver_config import SolverConfig
from rl.methods import METHODS, Kind

Settings = tuple[tuple[str, Any], ...]


@dataclass(frozen=True)
class Step:
    """One step of a cell: the command it records (``python -m MODULE ARGS``, ``{cell}``
    standing for the cell's folder), the command's name (its one-line errors and the marker
    of the folders it writes), whether the command line asks for no progress output, and the
    library call that does it, given the cell's folder and the concrete arguments."""

    module: str
    args: tuple[str, ...]
    prog: str
    call: Callable[[Path, list[str]], int | None]  # its exit code (None: 0)
    quiet: bool = True

    def command(self, python: str = sys.executable) -> list[str]:
        """The command line the step records."""
        return [python, "-m", self.module, *self.args]


def concrete_args(args: Sequence[str], folder: Path) -> list[str]:
    """A step's arguments with ``{cell}`` replaced by the cell's folder."""
    return [a.replace(CELL_PLACEHOLDER, str(folder)) for a in args]


def cell_steps(cell: Cell, budget: Budget) -> list[Step]:
    """The steps that produce a cell's folder: the method's run, then the record its page
    draws from, if any."""
    steps = run_steps(cell, budget)
    if cell.record is not None:
        steps.append(record_step(cell, budget))
    return steps


def cell_commands(cell: Cell, budget: Budget) -> list[list[str]]:
    """The command lines the cell's steps record (``{cell}`` stands for its folder)."""
    return [step.command() for step in cell_steps(cell, budget)]


def solve_mode(cell: Cell) -> str:
    """``both`` (the cooperative optimum and the price of anarchy come with every solve) where
    the cell's polling model has a cooperative solver, else ``nash`` (solve-mfg refuses
    ``--mode both`` for it)."""
    polling = dict(cell.settings).get("solver.polling", SolverConfig().polling)
    return "both" if polling_model(polling).cooperative else "nash"


def run_steps(cell: Cell, budget: Budget) -> list[Step]:
    """The method's own steps: train-rl, or solve-mfg then evaluate-mfg."""
    sets = tuple(a for k, v in cell.settings for a in ("--set", f"{k}={fmt(v)}"))
    common = (*sets, "--seed", str(cell.seed), "--no-progress")
    evaluate = ("--eval-episodes", str(budget.eval_episodes), "--out", f"{CELL_PLACEHOLDER}/run")
    kind = METHODS[cell.method].kind
    if kind is Kind.HEURISTIC:
        return [Step("rl.cli", ("--algo", cell.method, *common, *evaluate), "train-rl",
                     lambda folder, _: _heuristic(cell, budget, folder))]
    if kind is Kind.LEARNER:
        return [Step("rl.cli", ("--algo", cell.method, *common, "--train-episodes",
                                str(budget.train_episodes), *evaluate), "train-rl",
                     lambda folder, _: _learner(cell, budget, folder))]
    mode = solve_mode(cell)
    solution = f"{CELL_PLACEHOLDER}/solution"
    return [
        Step("mfg.cli", (*sets, "--set", f"seed={cell.seed}", "--mode", mode, "--out",
                         solution), "solve-mfg",
             lambda folder, args: _solve(cell, mode, folder, args), quiet=False),
        Step("compare.cli", ("evaluate-mfg", "--solution", solution, *common, *evaluate),
             "mfaoi-compare", lambda folder, _: _flight(cell, budget, folder)),
    ]


def record_step(cell: Cell, budget: Budget) -> Step:
    """The :mod:`compare.simulations` step that writes the cell's record; the AoI-gap check
    runs the budget's evaluation episodes (at least two) per swarm size."""
    from compare.evaluation.page_records import DENSITY_EPISODES, PROG, write_record

    record = cell.record or ""
    episodes = max(2, budget.eval_episodes) if record == "consistency" else DENSITY_EPISODES
    shown = ("--episodes", str(episodes)) if record == "consistency" else ()
    return Step("compare.simulations", (record, "--cell", CELL_PLACEHOLDER, "--method",
                                        cell.method, *shown), PROG,
                lambda folder, _: write_record(folder, record, cell.method, episodes),
                quiet=False)


def _heuristic(cell: Cell, budget: Budget, folder: Path) -> int:
    from rl.heuristic_run import HeuristicOptions, evaluate_heuristic

    return evaluate_heuristic(HeuristicOptions(
        cell.method, folder / "run", settings=cell.settings, seed=cell.seed,
        eval_episodes=budget.eval_episodes, progress=False))


def _learner(cell: Cell, budget: Budget, folder: Path) -> int:
    from rl.train_command import train_learner  # torch
    from rl.train_run import TrainOptions

    return train_learner(TrainOptions(
        cell.method, folder / "run", seed=cell.seed, train_episodes=budget.train_episodes,
        eval_episodes=budget.eval_episodes, progress=False, settings=cell.settings))


def _solve(cell: Cell, mode: str, folder: Path, args: list[str]) -> int:
    from mfg.solve_run import PROG, SolveOptions, solve_mfg

    return solve_mfg(SolveOptions(folder / "solution",
                                  settings=(*cell.settings, ("seed", cell.seed)), mode=mode,
                                  command=(PROG, *args)))


def _flight(cell: Cell, budget: Budget, folder: Path) -> int:
    from compare.evaluation.mfg_flight import COMMAND, PROG, FlightOptions, evaluate_mfg
    from mfg.solution_file import SolutionOptions

    set_command(f"{PROG} {COMMAND}")  # its folders are the subcommand's, as on the command line
    solution = SolutionOptions(folder / "solution", seed=cell.seed, settings=cell.settings)
    return evaluate_mfg(FlightOptions(solution, folder / "run", budget.eval_episodes))

