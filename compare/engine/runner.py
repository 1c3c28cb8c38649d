"""The sweep as a library call: :func:`open_sweep` reads and plans an experiment file for a
sweep folder (and refuses a folder that holds another experiment), :func:`run_sweep` runs
every cell not finished yet and writes the merged table. ``mfaoi-sweep`` (:mod:`.cli`) and
``mfaoi-compare report`` (:mod:`compare.pages.report_cli`) both call them.

Bad input raises :class:`mfg.runs.config.UserInputError` before anything is written; Ctrl-C
(and SIGTERM under :func:`mfg.runs.commandline.run_command`) raises ``KeyboardInterrupt``
after the running cells' processes are killed and the table is written.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from compare.engine.backends import run_cells
from compare.engine.cells import inspect_cell
from compare.engine.folder import SweepDir, check_sweep_folder
from compare.engine.hashing import grid_sha256
from compare.engine.lock import locked
from compare.engine.messages import PROG, say
from compare.engine.planning import Job, plan
from compare.engine.schedule import BACKENDS
from compare.engine.steps import utc_now
from compare.engine.supervise import Outcome
from compare.engine.table import table, write_table
from compare.engine.workers import LocalWorkers
from compare.experiments import Budget, Experiment, check_seeds
from compare.spec import load_spec
from mfg.runs.config import UserInputError
from mfg.runs.results import package_versions, write_json, write_text


@dataclass(frozen=True)
class RunOptions:
    """How a sweep runs its cells (not which cells): the backend, cells at a time (local; the
    CPUs of a local Ray instance), the Ray cluster to join, and whether recorded failures are
    kept instead of retried."""

    backend: str = "local"
    workers: int = os.cpu_count() or 1
    ray_address: str | None = None
    only_missing: bool = False

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise UserInputError(f"backend = {self.backend!r} is not allowed: expected one of"
                                 f" {', '.join(BACKENDS)}")


@dataclass(frozen=True)
class Sweep:
    """An experiment file planned for one sweep folder: the file (copied into the folder, so
    that ``mfaoi-sweep DIR/NAME.toml --out DIR`` resumes), the experiment as run (seeds
    overridden), its budget and its jobs in plan order."""

    source: Path
    experiment: Experiment
    budget: Budget
    jobs: tuple[Job, ...]
    folder: SweepDir


def open_sweep(source: str | Path, out: str | Path, *, seeds: tuple[int, ...] | None = None,
               train_episodes: int | None = None, eval_episodes: int | None = None,
               cpus_per_cell: float = 1.0, gpus_per_cell: float = 0.0) -> Sweep:
    """Read the experiment file, apply the overrides and plan its cells for ``out``; refuses
    (UserInputError, nothing written) a bad file or a folder that holds something else."""
    source, out = Path(source), Path(out)
    experiment = load_spec(source).grid_file("mfaoi-sweep")
    if seeds is not None:
        experiment = dataclasses.replace(experiment, seeds=seeds)
        check_seeds(experiment, "--seeds")
    budget = experiment.budget.scaled(train_episodes, eval_episodes)
    jobs = tuple(plan(experiment, budget, cpus_per_cell, gpus_per_cell))
    if out.exists() and not out.is_dir():
        raise UserInputError(f"--out {str(out)!r} exists and is not a folder")
    check_sweep_folder(out, experiment)
    return Sweep(source, experiment, budget, jobs, SweepDir(out))


def cell_states(sweep: Sweep) -> list[tuple[str, str]]:
    """(cell key, ``done`` / ``failed: why`` / ``to run``) for every planned cell."""
    out = []
    for job in sweep.jobs:
        state = inspect_cell(sweep.folder.cell(job.key), job)
        failed = sweep.folder.failure_error(job.key)
        out.append((job.key, "done" if state.valid else f"failed: {failed}" if failed
                    else "to run"))
    return out


def run_sweep(sweep: Sweep, options: RunOptions, command: Sequence[str],
              local: LocalWorkers | None = None) -> list[dict[str, Any]]:
    """Run every cell not finished yet and write ``results.csv``/``results.json``; returns the
    merged table's rows (one per planned cell, its status and metrics). ``command`` is the
    ``mfaoi-sweep`` command line that does the same, recorded in ``sweep.json``; ``local``: the
    local backend's workers when the caller keeps them open between sweeps."""
    experiment, root = sweep.experiment, sweep.folder.root
    meta = {"experiment": experiment.name, "grid_sha256": grid_sha256(experiment),
            "title": experiment.title,
            "budget": dataclasses.asdict(sweep.budget), "seeds": list(experiment.seeds)}
    with locked(root):
        check_sweep_folder(root, experiment)  # a sweep that held the lock may have begun it
        sweep.folder.cells.mkdir(exist_ok=True)
        todo = _prepare(sweep.jobs, sweep.folder, options.only_missing)
        _record_invocation(sweep, options, command,
                           meta | {"cells": len(sweep.jobs), "to_run": len(todo)})
        try:
            _run(todo, sweep.folder, options, local)
        finally:  # Ctrl-C included: the table then says which cells are missing
            rows = table(sweep.jobs, sweep.folder)
            write_table(rows, sweep.folder, meta)
    return rows


def _record_invocation(sweep: Sweep, options: RunOptions, command: Sequence[str],
                       meta: dict[str, Any]) -> None:
    """The experiment file (under its own name, so that ``mfaoi-sweep DIR/NAME.toml --out DIR``
    resumes) and how this invocation ran."""
    root = sweep.folder.root
    write_text(root / f"{meta['experiment']}.toml", sweep.source.read_text(encoding="utf-8"))
    write_json(root / "sweep.json", meta | {
        "argv": list(command), "backend": options.backend, "workers": options.workers,
        "ray_address": options.ray_address, "started": utc_now(),
        "versions": package_versions()})


def _prepare(jobs: Sequence[Job], sweep: SweepDir, only_missing: bool) -> list[Job]:
    """Remove stale staging and broken cell folders; return the jobs that still need a run."""
    for stale in sweep.remove_stale_stages():
        say(f"removed stale staging folder {stale.name}")
    todo, finished, skipped = [], 0, 0
    for job in jobs:
        state = inspect_cell(sweep.cell(job.key), job)
        if state.valid:
            finished += 1
            continue
        if sweep.cell(job.key).is_symlink():  # not ours: never followed nor deleted
            raise UserInputError(f"cell {str(sweep.cell(job.key))!r} is a symbolic link, not"
                                 " a cell folder of this sweep: remove it, then rerun")
        if sweep.cell(job.key).exists():
            say(f"redo {job.key}: {state.reason}")
            shutil.rmtree(sweep.cell(job.key))
        if only_missing and sweep.failure(job.key).exists():
            skipped += 1
            continue
        todo.append(job)
    note = f", {skipped} failed ones not retried (--only-missing)" if skipped else ""
    say(f"{finished} of {len(jobs)} cells kept, {len(todo)} to run{note}")
    return todo


def _run(todo: Sequence[Job], sweep: SweepDir, options: RunOptions,
         local: LocalWorkers | None) -> None:
    finished = 0

    def done(job: Job, outcome: Outcome) -> None:
        nonlocal finished
        finished += 1
        sweep.record(job, outcome)
        detail = f"{outcome.wall_time_s:.1f} s" if outcome.status == "done" else outcome.error
        say(f"[{finished}/{len(todo)}] {outcome.status} {job.key} ({detail})")

    if todo:
        run_cells(todo, sweep, options.backend, options.workers, options.ray_address, done,
                  local)


def sweep_command(source: Path, out: Path, options: RunOptions) -> list[str]:
    """The ``mfaoi-sweep`` command line that runs ``source`` into ``out`` with ``options``."""
    argv = [PROG, str(source), "--out", str(out), "--workers", str(options.workers)]
    if options.backend != "local":
        argv += ["--backend", options.backend]
    if options.ray_address:
        argv += ["--ray-address", options.ray_address]
    if options.only_missing:
        argv.append("--only-missing")
    return argv
