"""A sweep's cells on the one scheduler (:func:`compare.engine.schedule.schedule`): ``local``
runs up to N cells at a time as child processes of this one; ``ray`` sends one task per cell
to a Ray cluster (or a local Ray instance) with the cell's CPUs and GPUs declared and gets the
folder back as a tar.gz. :func:`run_cells` calls ``done(job, outcome)`` in the calling thread
as cells finish."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import shutil
import tarfile
import tempfile
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from pathlib import Path

from compare.engine.cells import inspect_cell
from compare.engine.folder import SweepDir
from compare.engine.messages import say
from compare.engine.planning import Job
from compare.engine.schedule import (
    Backend,
    dispatch,
    local_backend,
    ray_backend,
    ray_failure,
)
from compare.engine.supervise import Outcome, Supervisor, execute
from compare.engine.workers import LocalWorkers, WorkerPool

Done = Callable[[Job, Outcome], None]
Outcomes = Callable[[str, Future], Outcome]  # a finished cell's outcome, as its backend gives it


def run_cells(jobs: Sequence[Job], sweep: SweepDir, backend: str, workers: int,
              address: str | None, done: Done, local: LocalWorkers | None = None) -> None:
    """Every job on ``backend``: up to ``workers`` at a time (local; the CPUs of a local Ray
    instance), each cell's folder staged and renamed into place when it checks out. The local
    backend runs them on long-lived workers, cell after cell (the start-up paid once per
    worker): ``local``'s, kept open by the caller between sweeps, or this call's own."""
    by_key = {job.key: job for job in jobs}
    with contextlib.ExitStack() as stack:

        def on_ray() -> tuple[Backend, Outcomes]:
            where = ray_backend(workers, address, ray_cell, lambda key: (
                {"num_cpus": by_key[key].num_cpus, "num_gpus": by_key[key].num_gpus},
                (by_key[key],)))
            _warn_unmet(jobs)
            return where, lambda key, fut: _collect(fut, by_key[key], sweep)

        def on_local() -> tuple[Backend, Outcomes]:
            own = local if local is not None else stack.enter_context(LocalWorkers())
            where = local_backend(workers, lambda key, sup: _local_cell(
                by_key[key], sweep, sup, own.pool), sup=own.supervisor)
            return where, lambda key, fut: fut.result()

        def collect(key: str, outcome: Outcome) -> bool:
            done(by_key[key], outcome)
            return outcome.status == "done"

        dispatch(backend, list(by_key), {"local": on_local, "ray": on_ray}, collect)


def _local_cell(job: Job, sweep: SweepDir, sup: Supervisor, pool: WorkerPool) -> Outcome:
    if sup.stopping:
        return Outcome(job.key, "interrupted")
    stage: Path | None = None
    try:
        stage = sweep.new_stage(job.key)
        outcome = execute(job, stage, sup, pool=pool)
        if outcome.status == "done":
            sweep.install(stage, job.key)
        return outcome
    except Exception as exc:  # e.g. disk full, a name too long: this cell fails, not the sweep
        return Outcome(job.key, "failed", error=f"runner: {type(exc).__name__}: {exc}")
    finally:
        if stage is not None:
            shutil.rmtree(stage, ignore_errors=True)  # nothing left once installed


def ray_cell(job: Job) -> tuple[Outcome, bytes | None]:
    """The Ray task: run the cell in a scratch folder on the worker's node and send the folder
    back as a tar.gz, so the cluster needs no shared filesystem."""
    stage = Path(tempfile.mkdtemp(prefix=f"mfaoi-{job.key[:80]}-"))
    try:
        outcome = execute(job, stage, Supervisor())
        if outcome.status != "done":
            return outcome, None
        return outcome, pack_tar_gz(stage, sorted(p.name for p in stage.iterdir()))
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def pack_tar_gz(root: Path, names: Sequence[str]) -> bytes:
    """``root``'s entries ``names`` (files or folders, relative) as one tar.gz in memory."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        for name in names:
            tar.add(root / name, arcname=name)
    return buf.getvalue()


def unpack_tar_gz(blob: bytes, into: Path) -> None:
    """Unpack :func:`pack_tar_gz`'s archive into ``into`` (no path outside it, no links out)."""
    with tarfile.open(fileobj=io.BytesIO(blob), mode="r:gz") as tar:
        tar.extractall(into, filter="data")


def _warn_unmet(jobs: Sequence[Job]) -> None:
    """A task asking for more than the cluster has waits (an autoscaler may add nodes): say so
    instead of hanging silently."""
    import ray  # started by the ray backend

    resources = ray.cluster_resources()
    for name, need in (("CPU", max(j.num_cpus for j in jobs)),
                       ("GPU", max(j.num_gpus for j in jobs))):
        if need > resources.get(name, 0.0):
            say(f"warning: cells ask for {need:g} {name} but the Ray cluster has"
                 f" {resources.get(name, 0.0):g}: they wait until a node that has them joins")


def _collect(fut: Future, job: Job, sweep: SweepDir) -> Outcome:
    """A Ray task's result; a finished cell is unpacked into a staging folder, checked to have
    arrived whole, and renamed into place."""
    try:
        outcome, blob = fut.result()
    except Exception as exc:  # the worker died, the node was lost, ...
        return Outcome(job.key, "failed", error=ray_failure(exc), stderr_tail=str(exc)[-4000:])
    if outcome.status != "done" or blob is None:
        return outcome
    stage = sweep.new_stage(job.key)
    try:
        unpack_tar_gz(blob, stage)
        state = inspect_cell(stage, job)
        if not state.valid:
            return dataclasses.replace(outcome, status="failed",
                                       error=f"arrived broken: {state.reason}")
        sweep.install(stage, job.key)
        return outcome
    except (OSError, tarfile.TarError) as exc:
        return dataclasses.replace(outcome, status="failed",
                                   error=f"runner: {type(exc).__name__}: {exc}")
    finally:
        shutil.rmtree(stage, ignore_errors=True)
