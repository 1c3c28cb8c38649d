"""Backends: ``local`` runs up to N cells at a time as child processes of this one; ``ray``
sends one task per cell to a Ray cluster (or a local Ray instance) with the cell's CPUs and
GPUs declared and gets the folder back as a tar.gz. Ray is an optional extra, imported only
by :func:`run_ray`. Both call ``done(job, outcome)`` in the calling thread as cells finish."""

from __future__ import annotations

import dataclasses
import io
import shutil
import tarfile
import tempfile
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from compare.sweep.cells import inspect_cell
from compare.sweep.folder import SweepDir
from compare.sweep.messages import say
from compare.sweep.planning import Job
from compare.sweep.supervise import KILL_GRACE_S, Outcome, Supervisor, execute

BACKENDS = ("local", "ray")
Done = Callable[[Job, Outcome], None]


def run_local(jobs: Sequence[Job], sweep: SweepDir, workers: int, done: Done) -> None:
    """Up to ``workers`` cells at a time. The work happens in child processes; threads only
    wait on them, so nothing is pickled and one process owns every child when Ctrl-C comes."""
    sup = Supervisor()
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="cell")
    try:
        futures = {pool.submit(_local_cell, job, sweep, sup): job for job in jobs}
        for fut in as_completed(futures):
            done(futures[fut], fut.result())
    except BaseException:
        sup.stop()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _local_cell(job: Job, sweep: SweepDir, sup: Supervisor) -> Outcome:
    if sup.stopping:
        return Outcome(job.key, "interrupted")
    stage: Path | None = None
    try:
        stage = sweep.new_stage(job.key)
        outcome = execute(job, stage, sup)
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


def init_ray(workers: int, address: str | None) -> bool:
    """Join the cluster at ``address``, or start a local Ray instance with ``workers`` CPUs,
    unless Ray is running in this process already; returns whether it was started here (and
    so is the caller's to shut down)."""
    import ray  # optional extra: only the ray backends need it

    if ray.is_initialized():
        return False
    if address:
        ray.init(address=address)
    else:
        ray.init(num_cpus=workers, include_dashboard=False)
    return True


def run_ray(jobs: Sequence[Job], sweep: SweepDir, workers: int, address: str | None,
            done: Done) -> None:
    """One Ray task per cell with its CPUs/GPUs. No address: a local Ray instance with
    ``workers`` CPUs, shut down at the end; an address joins an existing cluster."""
    import ray  # optional extra: only this backend needs it

    started_here = init_ray(workers, address)
    _warn_unmet(ray.cluster_resources(), jobs)
    # No automatic retry: a failing cell is recorded and the next sweep re-runs it.
    task = ray.remote(max_retries=0)(ray_cell)
    refs = {task.options(num_cpus=j.num_cpus, num_gpus=j.num_gpus).remote(j): j for j in jobs}
    pending = list(refs)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            job = refs[ready[0]]
            done(job, _collect(ray, ready[0], job, sweep))
    except BaseException:
        # A cancel raises KeyboardInterrupt inside each running task, which kills its commands.
        for ref in pending:
            ray.cancel(ref)
        if pending:
            ray.wait(pending, num_returns=len(pending), timeout=2 * KILL_GRACE_S)
        raise
    finally:
        if started_here:
            ray.shutdown()


def _warn_unmet(resources: dict[str, float], jobs: Sequence[Job]) -> None:
    """A task asking for more than the cluster has waits (an autoscaler may add nodes): say so
    instead of hanging silently."""
    for name, need in (("CPU", max(j.num_cpus for j in jobs)),
                       ("GPU", max(j.num_gpus for j in jobs))):
        if need > resources.get(name, 0.0):
            say(f"warning: cells ask for {need:g} {name} but the Ray cluster has"
                 f" {resources.get(name, 0.0):g}: they wait until a node that has them joins")


def _collect(ray: Any, ref: Any, job: Job, sweep: SweepDir) -> Outcome:
    """Fetch a task's result; unpack a finished cell into a staging folder, check it arrived
    whole, and rename it into place."""
    try:
        outcome, blob = ray.get(ref)
    except ray.exceptions.RayError as exc:  # the worker died, the node was lost, ...
        text = str(exc)
        first = text.strip().splitlines()[0] if text.strip() else type(exc).__name__
        return Outcome(job.key, "failed", error=f"ray: {first}", stderr_tail=text[-4000:])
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
