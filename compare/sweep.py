"""``mfaoi-sweep``: run every cell of an experiment file and merge the results into one table.

    mfaoi-sweep experiments/tiny.toml --out results/tiny [--workers N]
    mfaoi-sweep experiments/fig3a.toml --out results/fig3a --backend ray --ray-address auto

Layout of ``--out DIR``::

    DIR/NAME.toml             the experiment file as it was read
    DIR/sweep.json            how the latest invocation ran (argv, budget, seeds, backend, versions)
                              and which experiment the folder holds (name, grid_sha256)
    DIR/cells/KEY/            one finished cell: what its commands wrote, logs/, cell.json (last)
    DIR/failed/KEY.json       why a cell's latest attempt failed (return codes, stderr tail)
    DIR/results.csv|.json     the merged table: one row per cell, its status and metrics

A cell runs in a staging folder (``DIR/cells/.KEY.partial-XXXX``) and is renamed into place only
after all its commands succeeded and its completion marker ``cell.json`` (cell spec, commands,
return codes, wall time, every file with size and sha256) was written last. So a folder
``DIR/cells/KEY`` is either complete or detectably broken, and a re-run of the same command
skips finished cells, redoes failed, broken or half-written ones and removes stale staging
folders. Only cells whose folder checks out are merged. A folder holds one experiment's sweep:
another experiment is refused (exit 2, nothing touched; see :func:`check_sweep_folder`).

Backends: ``local`` (default) runs up to ``--workers`` cells at a time, each as its own child
processes; ``ray`` sends one task per cell to a Ray cluster (or a local Ray instance) with the
cell's CPUs and GPUs declared. Ray is an optional extra, imported only by the ray backend.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import datetime
import fcntl
import hashlib
import io
import json
import math
import os
import platform
import shutil
import signal
import subprocess
import sys
import tarfile
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from compare.experiments import (
    CELL_PLACEHOLDER,
    Budget,
    Cell,
    Experiment,
    cell_commands,
    load_experiment,
)
from mfg.runs.commandline import Parser, run_command
from mfg.runs.config import UserInputError
from mfg.runs.results import package_versions, write_json, write_text
from rl.methods import METHODS, Kind

PROG = "mfaoi-sweep"
BACKENDS = ("local", "ray")
MARKER = "cell.json"
LOCK = ".sweep.lock"
SUMMARY = "run/summary.json"
PYTHON_PLACEHOLDER = "{python}"
STDERR_TAIL_CHARS = 4000
METRICS = ("avg_aoi_mean", "avg_aoi_ci95", "peak_aoi_mean", "peak_aoi_ci95", "episodes")
KILL_GRACE_S = 5.0
Status = Literal["done", "failed", "interrupted"]


# --------------------------------------------------------------------------------------------
# What to run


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
        return self.cell.key

    def spec(self) -> dict[str, Any]:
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


def _concrete(template: Sequence[str], folder: Path, python: str) -> list[str]:
    return [python if a == PYTHON_PLACEHOLDER else a.replace(CELL_PLACEHOLDER, str(folder))
            for a in template]


# --------------------------------------------------------------------------------------------
# Running one cell


@dataclass(frozen=True)
class Outcome:
    """How one attempt at a cell ended: ``done``, ``failed`` or ``interrupted`` (by us)."""

    key: str
    status: Status
    returncodes: tuple[int, ...] = ()
    wall_time_s: float = 0.0
    error: str = ""
    stderr_tail: str = ""


class Supervisor:
    """Tracks the child processes of running cells so that a stop kills every one of them.

    Each command gets its own session (process group): a stop kills the whole group, children
    of children included, and a terminal Ctrl-C reaches only the sweep, which then stops them.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._procs: set[subprocess.Popen] = set()
        self.stopping = False

    def run(self, argv: list[str], stdout: Path, stderr: Path) -> int:
        with open(stdout, "wb") as out, open(stderr, "wb") as err:
            with self._lock:
                if self.stopping:
                    return -signal.SIGTERM
                proc = subprocess.Popen(argv, stdout=out, stderr=err, stdin=subprocess.DEVNULL,
                                        start_new_session=True)
                self._procs.add(proc)
            try:
                return proc.wait()
            except BaseException:  # Ctrl-C or a Ray cancel inside this thread
                _kill_group(proc)
                raise
            finally:
                with self._lock:
                    self._procs.discard(proc)

    def stop(self) -> None:
        with self._lock:
            self.stopping = True
            procs = list(self._procs)
        for proc in procs:
            _kill_group(proc)


def _kill_group(proc: subprocess.Popen) -> None:
    """SIGTERM the command's process group, SIGKILL it if it lingers, and reap the command."""
    for sig, grace in ((signal.SIGTERM, KILL_GRACE_S), (signal.SIGKILL, None)):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, sig)
        try:
            proc.wait(timeout=grace)
            # The leader is gone; make sure nothing else of its group survives it.
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(proc.pid, signal.SIGKILL)
            return
        except subprocess.TimeoutExpired:
            continue


def execute(job: Job, stage: Path, sup: Supervisor, python: str = sys.executable) -> Outcome:
    """Run the job's commands into ``stage``; on success write the marker ``cell.json`` last."""
    logs = stage / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    started, t0 = _now(), time.perf_counter()
    codes: list[int] = []
    for i, template in enumerate(job.commands):
        err = logs / f"{i}.stderr"
        codes.append(sup.run(_concrete(template, stage, python), logs / f"{i}.stdout", err))
        if codes[-1] != 0:
            wall = time.perf_counter() - t0
            if sup.stopping:
                return Outcome(job.key, "interrupted", tuple(codes), wall)
            tail = _tail(err)
            return Outcome(job.key, "failed", tuple(codes), wall,
                           _describe_failure(i, codes[-1], tail), tail)
    wall = time.perf_counter() - t0
    problem = _summary_problem(stage)
    if problem:
        return Outcome(job.key, "failed", tuple(codes), wall, problem)
    write_json(stage / MARKER, {
        "format": 1, "cell": job.spec(), "budget": dataclasses.asdict(job.budget),
        "commands": [list(c) for c in job.commands],
        "returncodes": codes, "command_python": python, "host": platform.node(),
        "started": started, "finished": _now(), "wall_time_s": wall,
        "files": _file_list(stage),
    })
    return Outcome(job.key, "done", tuple(codes), wall)


def _describe_failure(index: int, code: int, tail: str) -> str:
    how = (f"killed by {signal.Signals(-code).name}" if code < 0 and -code in
           signal.valid_signals() else f"exit code {code}")
    last = next((line.strip() for line in reversed(tail.splitlines()) if line.strip()), "")
    return f"command {index + 1} {how}" + (f": {last}" if last else "")


def _tail(path: Path) -> str:
    with open(path, "rb") as fh:
        fh.seek(0, os.SEEK_END)
        fh.seek(max(0, fh.tell() - STDERR_TAIL_CHARS))
        return fh.read().decode("utf-8", errors="replace")


def _file_list(folder: Path) -> list[dict[str, Any]]:
    out = []
    for p in sorted(folder.rglob("*")):
        if p.is_file() and p.relative_to(folder).as_posix() != MARKER:
            out.append({"path": p.relative_to(folder).as_posix(), "size": p.stat().st_size,
                        "sha256": _sha256(p)})
    return out


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


# --------------------------------------------------------------------------------------------
# Checking a cell folder


@dataclass(frozen=True)
class CellState:
    """What is on disk for a cell: ``valid`` with its summary and marker, or why not."""

    valid: bool
    reason: str = ""
    summary: dict[str, Any] | None = None
    marker: dict[str, Any] | None = None


def inspect_cell(folder: Path, job: Job) -> CellState:
    """A folder counts only if its marker parses, matches this cell and these commands, every
    listed file is there with its size, and ``run/summary.json`` holds a finite average AoI."""
    if not folder.is_dir():
        return CellState(False, "no folder")
    try:
        marker = json.loads((folder / MARKER).read_text(encoding="utf-8"))
    except FileNotFoundError:
        return CellState(False, f"no {MARKER}")
    except (OSError, ValueError):
        return CellState(False, f"{MARKER} is not valid JSON")
    if not isinstance(marker, dict):
        return CellState(False, f"{MARKER} is not a JSON object")
    # The experiment's name is left out: the same cell from a renamed file is the same cell.
    cell = marker.get("cell")
    if not isinstance(cell, dict) or {**cell, "experiment": None} != {**job.spec(),
                                                                        "experiment": None}:
        return CellState(False, "made for another cell")
    # The commands carry the budget a method uses: a new --eval-episodes redoes every cell, a
    # new --train-episodes only the learners.
    if marker.get("commands") != [list(c) for c in job.commands]:
        return CellState(False, "made by other commands (another budget?)")
    problem = _files_problem(folder, marker.get("files")) or _summary_problem(folder)
    if problem:
        return CellState(False, problem)
    summary = json.loads((folder / SUMMARY).read_text(encoding="utf-8"))
    return CellState(True, summary=summary, marker=marker)


def _files_problem(folder: Path, files: Any) -> str:
    if not isinstance(files, list) or not files:
        return f"{MARKER} lists no files"
    for entry in files:
        try:
            path, size = folder / entry["path"], entry["size"]
        except (TypeError, KeyError):
            return f"{MARKER} has a malformed file entry"
        if not path.is_file():
            return f"{entry['path']} is missing"
        if path.stat().st_size != size:
            return f"{entry['path']} changed size"
    return ""


def _summary_problem(folder: Path) -> str:
    try:
        summary = json.loads((folder / SUMMARY).read_text(encoding="utf-8"))
    except FileNotFoundError:
        return f"no {SUMMARY}"
    except (OSError, ValueError):
        return f"{SUMMARY} is not valid JSON"
    value = summary.get("avg_aoi_mean") if isinstance(summary, dict) else None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return f"{SUMMARY} has no finite avg_aoi_mean"
    return ""


# --------------------------------------------------------------------------------------------
# The sweep folder


@dataclass(frozen=True)
class SweepDir:
    root: Path

    @property
    def cells(self) -> Path:
        return self.root / "cells"

    @property
    def failed(self) -> Path:
        return self.root / "failed"

    def cell(self, key: str) -> Path:
        return self.cells / key

    def failure(self, key: str) -> Path:
        return self.failed / f"{key}.json"

    def new_stage(self, key: str) -> Path:
        return Path(tempfile.mkdtemp(dir=self.cells, prefix=f".{key}.partial-"))

    def remove_stale_stages(self) -> list[Path]:
        """Staging folders left by a sweep that was killed (we hold the lock: none is live)."""
        stale = [p for p in self.cells.glob(".*.partial-*") if p.is_dir()]
        for p in stale:
            shutil.rmtree(p, ignore_errors=True)
        return stale

    def install(self, stage: Path, key: str) -> None:
        """Rename a complete staging folder into place (a broken old folder is moved aside
        first: a folder cannot be renamed onto a non-empty one)."""
        final = self.cell(key)
        if final.exists():
            aside = Path(tempfile.mkdtemp(dir=self.cells, prefix=f".{key}.partial-old-"))
            os.replace(final, aside / "old")
            os.replace(stage, final)
            shutil.rmtree(aside, ignore_errors=True)
        else:
            os.replace(stage, final)

    def record(self, job: Job, outcome: Outcome) -> None:
        """Keep why the latest attempt failed; a success clears it."""
        if outcome.status == "done":
            with contextlib.suppress(FileNotFoundError):
                self.failure(job.key).unlink()
        elif outcome.status == "failed":
            write_json(self.failure(job.key), {
                "cell": job.spec(), "commands": [list(c) for c in job.commands],
                "returncodes": list(outcome.returncodes), "error": outcome.error,
                "stderr_tail": outcome.stderr_tail, "wall_time_s": outcome.wall_time_s,
                "finished": _now()})

    def failure_error(self, key: str) -> str | None:
        try:
            data = json.loads(self.failure(key).read_text(encoding="utf-8"))
            return str(data.get("error", "failed"))
        except FileNotFoundError:
            return None
        except (OSError, ValueError, AttributeError):
            return "failed (unreadable failure record)"


@contextlib.contextmanager
def locked(root: Path) -> Iterator[None]:
    """One sweep per folder: a second one would take the first one's staging folders for
    stale ones and delete them."""
    root.mkdir(parents=True, exist_ok=True)
    with open(root / LOCK, "w") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise UserInputError(f"another sweep is running in {str(root)!r}") from None
        yield


# --------------------------------------------------------------------------------------------
# Backends: both call ``done(job, outcome)`` in the calling thread as cells finish.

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
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode="w:gz") as tar:
            for p in sorted(stage.iterdir()):
                tar.add(p, arcname=p.name)
        return outcome, buf.getvalue()
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def run_ray(jobs: Sequence[Job], sweep: SweepDir, workers: int, address: str | None,
            done: Done) -> None:
    """One Ray task per cell with its CPUs/GPUs. No address: a local Ray instance with
    ``workers`` CPUs, shut down at the end; an address joins an existing cluster."""
    import ray  # optional extra: only this backend needs it

    started_here = not ray.is_initialized()
    if started_here:
        if address:
            ray.init(address=address)
        else:
            ray.init(num_cpus=workers, include_dashboard=False)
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
            _say(f"warning: cells ask for {need:g} {name} but the Ray cluster has"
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
        with tarfile.open(fileobj=io.BytesIO(blob), mode="r:gz") as tar:
            tar.extractall(stage, filter="data")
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


# --------------------------------------------------------------------------------------------
# The merged table


def table(jobs: Sequence[Job], sweep: SweepDir) -> list[dict[str, Any]]:
    """One row per planned cell, in plan order, read back from disk: only cells whose folder
    checks out carry metrics; the others are ``failed`` (with why) or ``missing``."""
    rows = []
    for job in jobs:
        c = job.cell
        row: dict[str, Any] = {"experiment": c.experiment, "method": c.method}
        row |= dict(c.settings)
        row |= {"seed": c.seed, "status": "missing"} | dict.fromkeys(METRICS, None)
        row |= {"wall_time_s": None, "folder": None, "error": ""}
        state = inspect_cell(sweep.cell(job.key), job)
        if state.valid:
            assert state.summary is not None and state.marker is not None
            row |= {m: state.summary.get(m) for m in METRICS}
            row |= {"status": "done", "wall_time_s": state.marker.get("wall_time_s"),
                    "folder": f"cells/{job.key}"}
        elif (error := sweep.failure_error(job.key)) is not None:
            row |= {"status": "failed", "error": error}
        rows.append(row)
    return rows


def write_table(rows: list[dict[str, Any]], sweep: SweepDir, meta: dict[str, Any]) -> None:
    columns = list(dict.fromkeys(k for row in rows for k in row))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        # repr keeps every digit: the CSV reproduces the JSON's floats exactly.
        writer.writerow({k: ("" if v is None else repr(v) if isinstance(v, float) else v)
                         for k, v in row.items()})
    write_text(sweep.root / "results.csv", buf.getvalue())
    write_json(sweep.root / "results.json", meta | {"counts": counts(rows), "columns": columns,
                                                    "rows": rows})


def counts(rows: Sequence[dict[str, Any]]) -> dict[str, int]:
    return {s: sum(r["status"] == s for r in rows) for s in ("done", "failed", "missing")}


# --------------------------------------------------------------------------------------------
# The command


@dataclass(frozen=True)
class Options:
    experiment: Path
    out: Path
    backend: str
    workers: int
    ray_address: str | None
    budget_override: tuple[int | None, int | None]
    seeds: tuple[int, ...] | None
    only_missing: bool
    dry_run: bool
    cpus_per_cell: float
    gpus_per_cell: float


def _parser() -> Parser:
    p = Parser(prog=PROG, description="Run every cell of an experiment file (resumable) and"
               " merge the results into DIR/results.csv and DIR/results.json.")
    p.add_argument("experiment", metavar="EXPERIMENT.toml")
    p.add_argument("--out", required=True, metavar="DIR", help="sweep folder (resumed if it"
                   " exists)")
    p.add_argument("--backend", choices=BACKENDS, default="local")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="N",
                   help="cells at a time (local); CPUs of the local Ray instance (ray without"
                   " --ray-address). Default: the CPU count")
    p.add_argument("--ray-address", metavar="ADDR", help="join this Ray cluster (e.g. auto or"
                   " HOST:6379); without it --backend ray starts a local instance")
    p.add_argument("--train-episodes", type=int, metavar="N", help="override the budget")
    p.add_argument("--eval-episodes", type=int, metavar="K", help="override the budget")
    p.add_argument("--seeds", metavar="S,S,...", help="override the seeds, e.g. 0,1,2")
    p.add_argument("--only-missing", action="store_true", help="run only cells never tried:"
                   " keep recorded failures instead of retrying them")
    p.add_argument("--dry-run", action="store_true", help="print each cell's state and exit")
    p.add_argument("--cpus-per-cell", type=float, default=1.0, metavar="C",
                   help="CPUs each Ray task declares (default 1)")
    p.add_argument("--gpus-per-cell", type=float, default=0.0, metavar="G",
                   help="GPUs each learner/mfg Ray task declares (default 0; heuristics 0)")
    return p


def parse_options(argv: Sequence[str] | None) -> Options:
    a = _parser().parse_args(argv)
    for name in ("workers", "train_episodes", "eval_episodes"):
        value = getattr(a, name)
        if value is not None and value < 1:
            raise UserInputError(f"--{name.replace('_', '-')} = {value} is out of range:"
                                 " allowed [1, inf]")
    if a.cpus_per_cell <= 0 or a.gpus_per_cell < 0:
        raise UserInputError("--cpus-per-cell must be > 0 and --gpus-per-cell >= 0")
    if a.ray_address and a.backend != "ray":
        raise UserInputError("--ray-address needs --backend ray")
    return Options(Path(a.experiment), Path(a.out), a.backend, a.workers, a.ray_address,
                   (a.train_episodes, a.eval_episodes), parse_seeds(a.seeds), a.only_missing,
                   a.dry_run, a.cpus_per_cell, a.gpus_per_cell)


def parse_seeds(text: str | None) -> tuple[int, ...] | None:
    if text is None:
        return None
    parts = [s.strip() for s in text.split(",")]
    if not all(p.isdigit() for p in parts):
        raise UserInputError(f"--seeds {text!r}: expected integers >= 0 separated by commas,"
                             " e.g. 0,1,2")
    seeds = tuple(int(p) for p in parts)
    if len(set(seeds)) != len(seeds):
        raise UserInputError(f"--seeds {text!r} repeats a seed")
    return seeds


def _main(argv: Sequence[str] | None) -> int:
    opts = parse_options(argv)
    experiment = load_experiment(opts.experiment)
    if opts.seeds is not None:
        experiment = dataclasses.replace(experiment, seeds=opts.seeds)
    budget = experiment.budget.scaled(*opts.budget_override)
    jobs = plan(experiment, budget, opts.cpus_per_cell, opts.gpus_per_cell)
    if opts.out.exists() and not opts.out.is_dir():
        raise UserInputError(f"--out {str(opts.out)!r} exists and is not a folder")
    check_sweep_folder(opts.out, experiment)
    sweep = SweepDir(opts.out)
    if opts.dry_run:
        return _dry_run(jobs, sweep)
    meta = {"experiment": experiment.name, "grid_sha256": grid_sha256(experiment),
            "title": experiment.title,
            "budget": dataclasses.asdict(budget), "seeds": list(experiment.seeds)}
    with locked(sweep.root):
        check_sweep_folder(sweep.root, experiment)  # a sweep that held the lock may have begun it
        sweep.cells.mkdir(exist_ok=True)
        todo = _prepare(jobs, sweep, opts.only_missing)
        _record_invocation(sweep, opts, argv, meta | {"cells": len(jobs), "to_run": len(todo)})
        try:
            _run(todo, sweep, opts)
        finally:  # Ctrl-C included: the table then says which cells are missing
            rows = table(jobs, sweep)
            write_table(rows, sweep, meta)
    n = counts(rows)
    print(f"{PROG}: {n['done']} done, {n['failed']} failed, {n['missing']} missing of"
          f" {len(rows)} cells -> {sweep.root / 'results.csv'}", file=sys.stderr)
    return 0 if n["done"] == len(rows) else 1


def _record_invocation(sweep: SweepDir, opts: Options, argv: Sequence[str] | None,
                       meta: dict[str, Any]) -> None:
    """The experiment file (under its own name, so that ``mfaoi-sweep DIR/NAME.toml --out DIR``
    resumes) and how this invocation ran."""
    text = opts.experiment.read_text(encoding="utf-8")
    write_text(sweep.root / f"{meta['experiment']}.toml", text)
    write_json(sweep.root / "sweep.json", meta | {
        "argv": [PROG, *(sys.argv[1:] if argv is None else argv)], "backend": opts.backend,
        "workers": opts.workers, "ray_address": opts.ray_address, "started": _now(),
        "versions": package_versions()})


def grid_sha256(experiment: Experiment) -> str:
    """A hash of what the experiment's cells are made of: its methods, common settings and grid
    (keys in any order). Seeds and budget are left out: ``--seeds`` and a new budget resume the
    same experiment (they add or redo cells); the name, title and figure are left out too."""
    spec = {"methods": list(experiment.methods),
            "set": [[k, v] for k, v in experiment.settings],
            "grid": sorted([k, list(v)] for k, v in experiment.grid)}
    text = json.dumps(spec, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def check_sweep_folder(out: Path, experiment: Experiment) -> None:
    """Resume only a sweep folder of the same experiment; never write into another kind of
    folder, nor into another experiment's sweep (its ``results.csv`` would be replaced).

    *The same experiment* is the one ``sweep.json`` records: the same name (the file's ``name``
    or stem; the file may have been edited: new grid values and seeds add cells), or the same
    methods, settings and grid (:func:`grid_sha256`: the same file renamed, e.g. the copy
    ``DIR/NAME.toml``). A ``sweep.json`` from before the hash was recorded is compared with
    the experiment file the folder keeps, ``DIR/NAME.toml``."""
    if not out.is_dir() or all(p.name == LOCK for p in out.iterdir()):
        return  # new, or empty but for the lock of a sweep that began it
    record = out / "sweep.json"
    if not record.is_file():
        raise UserInputError(f"--out {str(out)!r} exists and is not a sweep folder: choose an"
                             " empty or new folder")
    try:
        data = json.loads(record.read_text(encoding="utf-8"))
        name = data["experiment"]
        if not isinstance(name, str):
            raise TypeError(name)
    except (OSError, UnicodeDecodeError, ValueError, TypeError, KeyError):
        raise UserInputError(f"{str(record)!r} is unreadable or names no experiment: --out"
                             f" {str(out)!r} cannot be checked; choose another folder"
                             ) from None
    if name == experiment.name:
        return
    recorded = data.get("grid_sha256")
    if not isinstance(recorded, str):  # written before the hash was recorded
        with contextlib.suppress(UserInputError, OSError, ValueError):
            recorded = grid_sha256(load_experiment(out / f"{name}.toml"))
    if recorded == grid_sha256(experiment):
        return
    raise UserInputError(f"--out {str(out)!r} holds the sweep of experiment {name!r}, not"
                         f" {experiment.name!r} (other methods, settings or grid): choose"
                         " another folder; a folder resumes only its own experiment")


def _prepare(jobs: Sequence[Job], sweep: SweepDir, only_missing: bool) -> list[Job]:
    """Remove stale staging and broken cell folders; return the jobs that still need a run."""
    for stale in sweep.remove_stale_stages():
        _say(f"removed stale staging folder {stale.name}")
    todo, finished, skipped = [], 0, 0
    for job in jobs:
        state = inspect_cell(sweep.cell(job.key), job)
        if state.valid:
            finished += 1
            continue
        if sweep.cell(job.key).exists():
            _say(f"redo {job.key}: {state.reason}")
            shutil.rmtree(sweep.cell(job.key))
        if only_missing and sweep.failure(job.key).exists():
            skipped += 1
            continue
        todo.append(job)
    note = f", {skipped} failed ones not retried (--only-missing)" if skipped else ""
    _say(f"{finished} of {len(jobs)} cells kept, {len(todo)} to run{note}")
    return todo


def _run(todo: Sequence[Job], sweep: SweepDir, opts: Options) -> None:
    finished = 0

    def done(job: Job, outcome: Outcome) -> None:
        nonlocal finished
        finished += 1
        sweep.record(job, outcome)
        detail = f"{outcome.wall_time_s:.1f} s" if outcome.status == "done" else outcome.error
        _say(f"[{finished}/{len(todo)}] {outcome.status} {job.key} ({detail})")

    if not todo:
        return
    if opts.backend == "ray":
        run_ray(todo, sweep, opts.workers, opts.ray_address, done)
    else:
        run_local(todo, sweep, opts.workers, done)


def _dry_run(jobs: Sequence[Job], sweep: SweepDir) -> int:
    for job in jobs:
        state = inspect_cell(sweep.cell(job.key), job)
        failed = sweep.failure_error(job.key)
        what = "done" if state.valid else f"failed: {failed}" if failed else "to run"
        print(f"{job.key}\t{what}")
    return 0


def _say(text: str) -> None:
    print(f"{PROG}: {text}", file=sys.stderr, flush=True)


def _terminate(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt  # SIGTERM (a scheduler, kill) stops as cleanly as Ctrl-C


def main(argv: Sequence[str] | None = None) -> int:
    old = signal.signal(signal.SIGTERM, _terminate) if _main_thread() else None
    try:
        return run_command(_main, PROG, argv)
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


if __name__ == "__main__":
    sys.exit(main())
