"""A seeds plan's runs several at a time on the scheduler of ``mfaoi-sweep``
(:func:`compare.engine.schedule.schedule`): ``local`` (child processes on this machine, up to
``--workers`` at once) or ``ray`` (one Ray task per run on a cluster or a local Ray instance,
the run's folder sent back as a tar.gz, so the nodes need no shared filesystem).

A run is the same code as on the one-at-a-time path (:func:`compare.seeds.cells.run_cell`), in a
child process ``python -m compare.cell seeds OUT METHOD SEED`` (the engine's one child command,
:mod:`compare.cell`) that reads ``OUT/plan.toml``. A
stop (Ctrl-C, SIGTERM) reaches each child as SIGTERM: a learner finishes its iteration, writes
its checkpoint and exits, and the next invocation resumes it (local backend; a Ray task's
scratch folder is lost with it, as a cancelled sweep cell is). What trains nothing (heuristics,
the MFG controller, which share one solve) is evaluated in this process while the children
train. A sampled BenchMARL run reads the actor of its mode-scored sibling, so it starts when
that one has finished.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from pathlib import Path

from compare.cell import seeds_argv
from compare.engine.backends import pack_tar_gz, unpack_tar_gz
from compare.engine.schedule import (
    Backend,
    dispatch,
    local_backend,
    ray_backend,
    ray_failure,
)
from compare.engine.supervise import KILL_GRACE_S, Supervisor, last_line
from compare.seeds.cells import CELLS, RESULT, cell_folder, checked_result, has_result, run_cell
from mfg.runs.config import UserInputError
from mfg.runs.results import install_folder, is_ours, remove_results_folder
from rl.methods import variant

LOGS = "logs"
Run = tuple[str, int]
Log = Callable[[str], None]
Finish = Callable[[Run, Future], str]  # a finished run's error, "" when it succeeded


def prerequisite(plan, name: str, seed: int) -> Run | None:
    """The run whose output this one reads: a sampled BenchMARL run's mode-scored sibling (the
    same algorithm, seed and budget; without one it trains its own actor)."""
    method = variant(name)
    if (method.sampled and method.algo in plan.methods and seed in plan.seeds_for(method.algo)
            and plan.episodes_for(method.algo) == plan.episodes_for(name)):
        return method.algo, seed
    return None


def trains(name: str) -> bool:
    """Whether the run trains something (and so goes to a worker)."""
    return variant(name).trains


def run_parallel(plan, out: Path, runs: Sequence[Run], backend: str, workers: int,
                 ray_address: str | None, log: Log) -> None:
    """Every unfinished run of ``runs`` into ``out`` on the one scheduler
    (:func:`compare.engine.schedule.schedule`): the training ones on ``backend`` (up to
    ``workers`` at a time), the rest here meanwhile. A run that fails is recorded and the others
    go on; then UserInputError names the failed runs and their logs (the finished ones are
    kept: rerun to retry)."""
    remote = [r for r in runs if trains(r[0])]
    here = [r for r in runs if not trains(r[0])]
    failures: dict[Run, str] = {}

    def failed(run: Run, why: str) -> None:
        failures[run] = why
        log(f"{run[0]} seed {run[1]}: failed: {why}")

    def collect(run: Run, error: str) -> bool:
        if error:
            failed(run, error)
        else:
            log(_done_line(out, plan, run))
        return not error

    def evaluate_here() -> None:  # cheap: evaluated while the workers train
        if remote:
            log(f"{len(remote)} training runs on Ray" if backend == "ray" else
                f"{len(remote)} training runs, {workers} at a time: logs in {out / LOGS}")
        for name, seed in here:
            try:
                run_cell(plan, name, seed, out, log)
            except Exception as exc:  # e.g. solve-mfg failed: the training runs go on
                failed((name, seed), str(exc))

    dispatch(backend, remote, {"local": lambda: _local_backend(plan, out, workers),
                               "ray": lambda: _ray_backend(plan, out, workers, ray_address)},
             collect, prerequisite=lambda run: prerequisite(plan, *run),
             blocked=lambda run, pre: failed(run, f"{pre[0]} seed {pre[1]}, whose actor it"
                                             " reads, failed"),
             meanwhile=evaluate_here, stopping=lambda n: log(stopping_line(n, workers)))
    if failures:
        first, why = next(iter(failures.items()))
        raise UserInputError(f"{len(failures)} of the {len(runs)} runs left to do failed"
                             f" (first: {first[0]} seed {first[1]}: {why}); the finished ones"
                             " are kept: rerun the same command to retry the others")


def stopping_line(running: int, workers: int) -> str:
    """What a stop says: the runs that run now (the pool runs ``workers`` of the ``running``
    ones it was given; the rest wait and never start)."""
    n = min(running, workers)
    return (f"stopping: the {n} running run{'s' if n != 1 else ''} write"
            f"{'' if n != 1 else 's'} {'their' if n != 1 else 'its'} checkpoint"
            f"{'s' if n != 1 else ''} first (a second Ctrl-C kills them)")


def _done_line(out: Path, plan, run: Run) -> str:
    name, seed = run
    r = checked_result(cell_folder(out, name, plan.episodes_for(name), seed) / RESULT, plan,
                        name, seed)
    return (f"{name} seed {seed}: {r['avg_aoi_mean']:.3f} ± {r['avg_aoi_ci95']:.3f} s"
            f" ({r['train_seconds']:.0f} s)")


def _last_line(path: Path) -> str:
    try:
        return last_line(path.read_text(encoding="utf-8", errors="replace"))
    except OSError:
        return ""


def _result_problem(out: Path, plan, run: Run) -> str:
    name, seed = run
    if not has_result(cell_folder(out, name, plan.episodes_for(name), seed)):
        return "it wrote no result"
    return ""


# --------------------------------------------------------------------------------------------
# local: child processes of this one, each in its own process group
def _local_backend(plan, out: Path, workers: int) -> tuple[Backend, Finish]:
    logs = out / LOGS
    logs.mkdir(parents=True, exist_ok=True)

    def log_file(run: Run, stream: str) -> Path:
        return logs / f"{run[0]}__seed={run[1]}.{stream}"

    def work(run: Run, sup: Supervisor) -> int:
        return sup.run(seeds_argv(out, *run), log_file(run, "stdout"), log_file(run, "stderr"))

    def finish(run: Run, fut: Future) -> str:
        code = fut.result()
        if code != 0:
            err = log_file(run, "stderr")
            return f"exit code {code}: {_last_line(err)} (log {err})"
        return _result_problem(out, plan, run)

    # grace None: a learner ends its iteration, however long, and checkpoints
    return local_backend(workers, work, grace_s=None), guarded(finish)


# --------------------------------------------------------------------------------------------
# ray: one task per run in a scratch folder on its node; inputs and the folder travel as tar.gz
def _ray_backend(plan, out: Path, workers: int, address: str | None
                 ) -> tuple[Backend, Finish]:
    try:
        import ray  # noqa: F401  (optional extra: only this backend needs it)
    except ImportError:
        raise UserInputError("--backend ray needs the ray extra (pip install -e '.[ray]')"
                             ) from None
    plan_text = (out / "plan.toml").read_text(encoding="utf-8")
    where = ray_backend(workers, address, ray_run, lambda run: (
        {"num_cpus": 1}, (plan_text, run[0], run[1],
                          pack_tar_gz(out, _inputs(plan, out, *run)))))

    def finish(run: Run, fut: Future) -> str:
        try:
            code, tail, blob = fut.result()
        except Exception as exc:  # the worker died, the node was lost, ...
            return ray_failure(exc)
        if code != 0 or blob is None:
            return f"exit code {code}: {tail}"
        _unpack_into(out, blob)
        return _result_problem(out, plan, run)

    return where, guarded(finish)


def guarded(finish: Finish) -> Finish:
    """``finish`` with any error of its own (a broken archive, a full disk) as the run's
    failure: that run fails, not the rest."""
    def safe(run: Run, fut: Future) -> str:
        try:
            return finish(run, fut)
        except Exception as exc:
            return f"{type(exc).__name__}: {exc}"
    return safe


def _inputs(plan, out: Path, name: str, seed: int) -> list[str]:
    """What a run reads from ``out`` besides its plan: its sibling's folder (sampled BenchMARL),
    and its own unfinished training folder (a checkpoint to resume)."""
    paths = []
    pre = prerequisite(plan, name, seed)
    if pre is not None:
        paths.append(cell_folder(out, pre[0], plan.episodes_for(pre[0]), pre[1]))
    final = cell_folder(out, name, plan.episodes_for(name), seed)
    paths.append(final.parent / f".{final.name}.training")
    return [str(p.relative_to(out)) for p in paths if p.is_dir()]


def ray_run(plan_text: str, name: str, seed: int, inputs: bytes
            ) -> tuple[int, str, bytes | None]:
    """The Ray task: the run in a scratch folder on this node; returns (exit code, the log's last
    line, the finished run's folder as a tar.gz)."""
    scratch = Path(tempfile.mkdtemp(prefix=f"mfaoi-seeds-{name}-{seed}-"))
    try:
        (scratch / "plan.toml").write_text(plan_text, encoding="utf-8")
        unpack_tar_gz(inputs, scratch)
        before = {p.name for p in (scratch / CELLS).iterdir()} if (scratch / CELLS).is_dir() \
            else set()
        log = scratch / "run.stderr"
        # a cancelled task's scratch folder goes with it: no use waiting for a checkpoint
        code = Supervisor(grace_s=KILL_GRACE_S).run(seeds_argv(scratch, name, seed),
                                                     scratch / "run.stdout", log)
        made = [f"{CELLS}/{p.name}" for p in sorted((scratch / CELLS).iterdir())
                if p.name not in before and has_result(p)] \
            if (scratch / CELLS).is_dir() else []
        if code != 0 or not made:
            return code, _last_line(log), None
        return code, "", pack_tar_gz(scratch, made)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _unpack_into(out: Path, blob: bytes) -> None:
    """Unpack a finished run's folder next to its place and rename it in (never over a
    finished one)."""
    stage = Path(tempfile.mkdtemp(prefix=".ray-", dir=out))
    try:
        unpack_tar_gz(blob, stage)
        for folder in sorted((stage / "cells").iterdir()):
            target = out / "cells" / folder.name
            target.parent.mkdir(exist_ok=True)
            if target.exists() and not has_result(target):
                remove_results_folder(target)  # its result.json was deleted: computed again
            if not target.exists():
                install_folder(folder, target, overwrite=False)
            training = target.parent / f".{target.name}.training"
            if is_ours(training):  # the checkpoint it resumed, finished remotely
                remove_results_folder(training)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
