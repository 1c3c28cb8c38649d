"""The sweep runner: every cell of an experiment file, run resumably into one folder and merged
into one table. The command is ``mfaoi-sweep`` (:mod:`compare.engine.cli`); the library API is
:func:`open_sweep` and :func:`run_sweep` (:mod:`compare.engine.runner`), and a cell's folder is
judged by :func:`inspect_cell` (:mod:`compare.engine.cells`).

One concept per module: :mod:`~compare.engine.planning` (cells as jobs and their commands),
:mod:`~compare.engine.supervise` (a cell's process under one supervisor),
:mod:`~compare.engine.workers` (the local backend's long-lived workers),
:mod:`~compare.engine.steps` (that child: the cell's commands called in process, the marker last),
:mod:`~compare.engine.hashing`, :mod:`~compare.engine.cells` (the test of *finished*),
:mod:`~compare.engine.lock`, :mod:`~compare.engine.folder` (the sweep folder),
:mod:`~compare.engine.backends` (local and Ray), :mod:`~compare.engine.table` (the merged
table), :mod:`~compare.engine.runner` and :mod:`~compare.engine.cli`.

Layout of ``--out DIR``::

    DIR/NAME.toml             the experiment file as it was read
    DIR/sweep.json            how the latest invocation ran (argv, budget, seeds, backend, versions)
                              and which experiment the folder holds (name, grid_sha256)
    DIR/cells/KEY/            one finished cell: what its commands wrote, job.json, logs/,
                              cell.json (last)
    DIR/failed/KEY.json       why a cell's latest attempt failed (return codes, stderr tail)
    DIR/results.csv|.json     the merged table: one row per cell, its status and metrics

A cell runs in a staging folder (``DIR/cells/.KEY.partial-XXXX``) and is renamed into place only
after all its commands succeeded and its completion marker ``cell.json`` (cell spec, commands,
return codes, wall time, every file with size and sha256) was written last. So a folder
``DIR/cells/KEY`` is either complete or detectably broken, and a re-run of the same command
skips finished cells, redoes failed, broken or half-written ones and removes stale staging
folders. Only cells whose folder checks out are merged. A folder holds one experiment's sweep:
another experiment is refused (exit 2, nothing touched; see
:func:`compare.engine.folder.check_sweep_folder`).

Backends (chosen in one place, :func:`compare.engine.schedule.choose_backend`): ``local``
(default) runs up to ``--workers`` cells at a time on long-lived worker processes
(``python -m compare.cell worker``, :mod:`~compare.engine.workers`), each running cell after
cell, so that the interpreter, torch and the solver's compiled kernels load once per worker;
``ray`` sends one task per cell, which starts the one-cell child ``python -m compare.cell sweep
STAGE``, to a Ray cluster (or a local Ray instance) with the cell's CPUs and GPUs declared. Ray
is an optional extra, imported only by the ray backend. The MFG solve a cell needs in process
is :mod:`~compare.engine.equilibrium` (solved once per settings in a process).
"""

from compare.engine.cells import CellState, inspect_cell
from compare.engine.planning import Job, plan
from compare.engine.runner import RunOptions, Sweep, open_sweep, run_sweep

__all__ = ["CellState", "Job", "RunOptions", "Sweep", "inspect_cell", "open_sweep", "plan",
           "run_sweep"]
