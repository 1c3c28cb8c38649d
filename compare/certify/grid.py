"""Certify's grid on the experiment engine: every (layout, I) cell one task of
:func:`compare.engine.schedule.dispatch`, resumable (a finished cell is its
``cells/<layout>_I<size>.json`` in the run's folder, kept and never recomputed) on the local
backend (``--workers`` cells at a time, each a child process ``python -m compare.cell certify
WORK LAYOUT SIZE`` of the engine's one child command, its output in ``logs/``) or on Ray (one
task per cell in a scratch folder on its node, the solution sent with it and the cell's record
sent back, so the nodes need no shared filesystem).

A cell is made from the run's own settings, whichever process makes it
(:func:`compare.certify.cells.make_cell`). Each cell
draws its episodes from its own scenario's seed, so the grid's records do not depend on the
order or the backend that made them.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path
from typing import Any

from compare.cell import certify_argv
from compare.certify.cells import cell_path, make_cell
from compare.certify.certificates import CertifyConfig
from compare.engine.backends import pack_tar_gz, unpack_tar_gz
from compare.engine.schedule import (
    Backend,
    dispatch,
    inline_backend,
    local_backend,
    ray_backend,
    ray_failure,
)
from compare.engine.supervise import Supervisor, last_line
from mfg.runs.config import UserInputError
from mfg.runs.results import read_json, write_json

LOGS = "logs"
Task = tuple[str, int]  # (layout, swarm size)
Say = Callable[[str], None]


def run_grid(work: Path, cfg: CertifyConfig, backend: str = "local", workers: int = 1,
             address: str | None = None, log: Say = print) -> list[dict[str, Any]]:
    """Every (layout, I) cell of ``cfg`` into ``work/cells`` on ``backend``, the finished
    ones kept; then every cell's record, in the grid's order. A cell that fails leaves the
    others to finish; then one line names it and its log (rerun with ``--resume``)."""
    grid = [(layout, size) for layout in cfg.layout_list() for size in cfg.swarm_sizes()]
    todo = [task for task in grid if not cell_path(work, *task).is_file()]
    failures: dict[Task, str] = {}

    def collect(task: Task, error: str) -> bool:
        if error:
            failures[task] = error
        log(f"certify {task[0]} I={task[1]}: {'failed: ' + error if error else 'done'}")
        return not error

    if todo:
        dispatch(backend, todo, {"local": lambda: _local(work, workers, log),
                                 "ray": lambda: _ray(work, workers, address)}, collect)
    if failures:
        (layout, size), why = next(iter(failures.items()))
        raise UserInputError(f"{len(failures)} of the {len(todo)} certify cells left to do"
                             f" failed (first: {layout} I={size}: {why}); the finished ones are"
                             f" kept in {str(work)!r}: continue with --resume")
    return [read_json(cell_path(work, *task), "cell file") for task in grid]


def _local(work: Path, workers: int, log: Say) -> tuple[Backend, Callable[[Task, Future], str]]:
    """One worker: the cells one after another in this process (as the old loop ran them);
    more: each cell a child process, ``workers`` at a time (a cell seeds torch's global
    generator, which threads of one process would share)."""
    if workers == 1:
        run = read_json(work / "run.json", "run file")

        def make(task: Task) -> dict[str, Any]:
            layout, size = task
            return make_cell(run, Path(run["solution"]), layout, size,
                             lambda msg: log(f"certify {layout} I={size}: {msg}"))

        return inline_backend(make), lambda task, fut: _record(work, task, fut)
    logs = work / LOGS
    logs.mkdir(exist_ok=True)

    def log_file(task: Task, stream: str) -> Path:
        return logs / f"{task[0]}_I{task[1]}.{stream}"

    def work_on(task: Task, sup: Supervisor) -> int:
        return sup.run(certify_argv(work, *task), log_file(task, "stdout"),
                       log_file(task, "stderr"))

    def outcome(task: Task, fut: Future) -> str:
        code = fut.result()
        if code != 0:
            err = log_file(task, "stderr")
            tail = last_line(err.read_text(encoding="utf-8", errors="replace")
                             ) if err.is_file() else ""
            return f"exit code {code}: {tail} (log {err})"
        return "" if cell_path(work, *task).is_file() else "it wrote no cell"

    return local_backend(workers, work_on), outcome


def _ray(work: Path, workers: int, address: str | None
         ) -> tuple[Backend, Callable[[Task, Future], str]]:
    try:
        import ray  # noqa: F401  (optional extra: only this backend needs it)
    except ImportError:
        raise UserInputError("--backend ray needs the ray extra (pip install -e '.[ray]')"
                             ) from None
    run = read_json(work / "run.json", "run file")
    solution = Path(run["solution"])
    blob = pack_tar_gz(solution, sorted(p.name for p in solution.iterdir()))
    where = ray_backend(workers, address, ray_cell, lambda task: (
        {"num_cpus": 1}, (run, blob, *task)))

    def outcome(task: Task, fut: Future) -> str:
        try:
            fut.result()
        except Exception as exc:  # the worker died, the node was lost, ...
            return ray_failure(exc)
        return _record(work, task, fut)

    return where, outcome


def _record(work: Path, task: Task, fut: Future) -> str:
    """A cell made here or on Ray, written into ``work``: "" , or why it failed (one line)."""
    try:
        cell = fut.result()
    except UserInputError as exc:
        return str(exc)
    except Exception as exc:  # a cell's bug fails that cell, the others go on
        return f"{type(exc).__name__}: {exc}"
    write_json(cell_path(work, *task), cell)
    return ""


def ray_cell(run: dict[str, Any], solution: bytes, layout: str, size: int) -> dict[str, Any]:
    """The Ray task: the solution unpacked into a scratch folder on this node, the cell made
    there; its record goes back."""
    scratch = Path(tempfile.mkdtemp(prefix=f"mfaoi-certify-{layout}-{size}-"))
    try:
        unpack_tar_gz(solution, scratch)
        return make_cell(run, scratch, layout, size)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
