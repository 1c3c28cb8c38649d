"""An experiment folder's records read back, whichever pipeline wrote it: a multi-seed folder
of ``mfaoi-compare seeds`` (``plan.toml`` and ``cells/*/result.json``,
:mod:`compare.seeds.table`) or a grid sweep of ``mfaoi-sweep`` / ``mfaoi-compare report``
(``sweep.json``, the experiment file it keeps and ``cells/*/run/summary.json``, judged by the
sweep's own test). Nothing runs here; the claims read either kind
(:func:`compare.pages.claims_cli.cmd_claims`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from compare.engine import inspect_cell, plan
from compare.engine.folder import SweepDir
from compare.experiments import Budget, Experiment, load_experiment
from compare.pages.figures import CellResult
from mfg.runs.config import UserInputError
from mfg.runs.results import read_json

PLAN_FILE = "plan.toml"  # a seeds folder's
SWEEP_FILE = "sweep.json"  # a sweep folder's


@dataclass(frozen=True)
class SweepRecords:
    """The finished cells of one sweep folder, with the experiment at the budget and seeds it
    ran with (as ``sweep.json`` records them)."""

    folder: Path
    experiment: Experiment
    cells: list[CellResult]


def folder_kind(folder: Path) -> str:
    """``seeds`` or ``sweep``; any other folder is one line, exit 2."""
    if (folder / PLAN_FILE).is_file():
        return "seeds"
    if (folder / SWEEP_FILE).is_file():
        return "sweep"
    raise UserInputError(f"{str(folder)!r} is not a folder of mfaoi-compare seeds ({PLAN_FILE})"
                         f" nor of a sweep ({SWEEP_FILE})")


def collect(exp: Experiment, sweep_dir: Path) -> list[CellResult]:
    """The finished cells of an experiment, judged by the sweep's own test
    (:func:`compare.engine.inspect_cell`: marker, files, commands of this budget, summary)."""
    folder = SweepDir(sweep_dir)
    out = []
    for job in plan(exp, exp.budget):
        state = inspect_cell(folder.cell(job.key), job)
        if state.valid:
            out.append(CellResult(method=job.cell.method, settings=dict(job.cell.settings),
                                  seed=job.cell.seed, folder=folder.cell(job.key),
                                  summary=state.summary))
    return out


def read_sweep(folder: Path) -> SweepRecords:
    """A sweep folder's finished cells at the budget and seeds it ran with."""
    path = folder / SWEEP_FILE
    info = read_json(path, "sweep record", ("experiment", "budget", "seeds"))
    budget, seeds = info["budget"], info["seeds"]
    if (not isinstance(budget, dict) or set(budget) != {"train_episodes", "eval_episodes"}
            or not isinstance(seeds, list)
            or any(not isinstance(v, int) for v in (*budget.values(), *seeds))):
        raise UserInputError(f"sweep record {str(path)!r} is malformed: budget must hold the"
                             " integers train_episodes and eval_episodes, seeds a list of"
                             " integers")
    exp = load_experiment(folder / f"{info['experiment']}.toml")
    exp = replace(exp, budget=Budget(**budget), seeds=tuple(seeds))
    cells = collect(exp, folder)
    if not cells:
        raise UserInputError(f"{str(folder)!r} holds no finished cell of its sweep")
    return SweepRecords(folder, exp, cells)
