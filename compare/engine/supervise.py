"""Subprocess supervision: running a cell (or a seeds run) as one child process in its own
process group, so that a stop kills all of it (children of children included); a sweep cell's
child is ``python -m compare.cell sweep STAGE`` (:func:`execute`), which runs the cell's steps
in process and writes its completion marker last (:mod:`compare.engine.steps`)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol

from compare.engine.cells import MARKER
from compare.engine.messages import say
from compare.engine.planning import Job
from compare.engine.steps import (
    CHILD_STDERR,
    CHILD_STDOUT,
    LOGS,
    OUTCOME,
    describe_failure,
    last_line,
    log_tail,
    sweep_argv,
    write_job,
)
from mfg.runs.parent import child_env
from mfg.runs.progress import duration, plain_interval

KILL_GRACE_S = 5.0
HEARTBEAT_S = 30.0  # between "still running" lines of a cell (MFAOI_PROGRESS_INTERVAL_S wins)
Status = Literal["done", "failed", "interrupted"]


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
    A supervisor killed without its clean-up (SIGKILL) leaves no child running either: each
    child learns its parent's death from the kernel (:mod:`mfg.runs.parent`).
    """

    def __init__(self, grace_s: float | None = KILL_GRACE_S) -> None:
        self.grace_s = grace_s  # between SIGTERM and SIGKILL; None: until they exit
        self._lock = threading.Lock()
        self._procs: set[subprocess.Popen] = set()
        self.stopping = False

    def run(self, argv: list[str], stdout: Path, stderr: Path, label: str = "",
            progress: Callable[[], Path] | None = None) -> int:
        """Run one command in its own process group, its output into ``stdout``/``stderr``;
        returns its exit code (minus the signal when killed). After :meth:`stop` nothing starts.
        While it runs, a line every :data:`HEARTBEAT_S` says so (``label``: which cell), with
        the last line of its log (``progress()``, ``stderr`` by default): a learner cell runs
        for minutes without a word of its own. This is the one layer that says so: the child
        and its steps never do."""
        with open(stdout, "wb") as out, open(stderr, "wb") as err:
            proc = self.spawn(argv, stdout=out, stderr=err, stdin=subprocess.DEVNULL)
            if proc is None:
                return -signal.SIGTERM
            try:
                return _wait_saying(proc, label, progress or (lambda: stderr))
            except BaseException:  # Ctrl-C or a Ray cancel inside this thread
                _kill_groups([proc], self.grace_s)
                raise
            finally:
                self.forget(proc)

    def spawn(self, argv: list[str], **streams: Any) -> subprocess.Popen | None:
        """Start ``argv`` in its own process group, tracked until :meth:`forget` (a stop kills
        it); None once stopping. A long-lived worker (:mod:`.workers`) is started here too."""
        with self._lock:
            if self.stopping:
                return None
            # child_env: the child stops when this process dies (mfg.runs.parent)
            proc = subprocess.Popen(argv, start_new_session=True, env=child_env(), **streams)
            self._procs.add(proc)
            return proc

    def forget(self, proc: subprocess.Popen) -> None:
        """No longer track ``proc`` (it has ended)."""
        with self._lock:
            self._procs.discard(proc)

    def stop(self) -> None:
        """Kill every running command's process group and start no more."""
        with self._lock:
            self.stopping = True
            procs = list(self._procs)
        _kill_groups(procs, self.grace_s)


def _wait_saying(proc: subprocess.Popen, label: str, log: Callable[[], Path]) -> int:
    """``proc.wait()``, with a progress line at intervals while it runs."""
    start = time.monotonic()
    interval = plain_interval(HEARTBEAT_S)
    while True:
        try:
            return proc.wait(timeout=interval if label and interval > 0 else None)
        except subprocess.TimeoutExpired:
            tail = last_line(log_tail(log()))
            say(f"{label}: still running, {duration(time.monotonic() - start)}"
                + (f" ({tail})" if tail else ""))


def _kill_groups(procs: list[subprocess.Popen], grace_s: float | None) -> None:
    """SIGTERM every command's process group at once, SIGKILL a group whose leader outlives
    ``grace_s`` (None: wait for it; an interruption of that wait, a second Ctrl-C, kills them
    all), and reap the commands; nothing of a group survives its leader."""
    for proc in procs:
        _signal_group(proc, signal.SIGTERM)
    deadline = None if grace_s is None else time.monotonic() + grace_s
    try:
        for proc in procs:
            try:
                proc.wait(timeout=None if deadline is None
                          else max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _signal_group(proc, signal.SIGKILL)
                proc.wait()
            _signal_group(proc, signal.SIGKILL)
    except BaseException:
        for proc in procs:
            _signal_group(proc, signal.SIGKILL)
        raise


def _signal_group(proc: subprocess.Popen, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, sig)


class CellRunner(Protocol):
    """Runs a staged cell in a process of its own and gives its exit code
    (:class:`compare.engine.workers.WorkerPool`)."""

    def run(self, stage: Path, label: str, progress: Callable[[], Path]) -> int:
        """The exit code of the cell staged in ``stage`` (``label`` names it in progress
        lines, ``progress()`` is the log whose last line they show)."""


def execute(job: Job, stage: Path, sup: Supervisor, python: str = sys.executable,
            pool: CellRunner | None = None) -> Outcome:
    """Run the job into ``stage`` (its steps in one process, the marker ``cell.json`` written
    last: :mod:`compare.engine.steps`): in one of the ``pool``'s long-lived workers
    (:mod:`.workers`), or without a pool in the engine's one-cell child command."""
    write_job(job, stage)
    (stage / LOGS).mkdir(exist_ok=True)
    t0 = time.perf_counter()
    if pool is not None:
        code = pool.run(stage, job.key, lambda: _running_log(stage))
    else:
        code = sup.run(sweep_argv(stage, python), stage / CHILD_STDOUT, stage / CHILD_STDERR,
                       label=job.key, progress=lambda: _running_log(stage))
    wall = time.perf_counter() - t0
    if sup.stopping:
        return Outcome(job.key, "interrupted", wall_time_s=wall)
    return _outcome(job, stage, code, wall)


def _outcome(job: Job, stage: Path, code: int, wall: float) -> Outcome:
    """What the child's exit code and its outcome file say: done (exit 0 and a marker), the
    failure it recorded, or, when it died without recording one (a signal, a crash), the step
    that was running and that step's log."""
    record = _read_outcome(stage)
    codes = tuple(record.get("returncodes", ()))
    if code == 0 and (stage / MARKER).is_file():
        return Outcome(job.key, "done", codes, wall)
    if "error" in record:
        return Outcome(job.key, "failed", codes, wall, str(record["error"]),
                       str(record.get("stderr_tail", "")))
    step = record.get("step")
    if not isinstance(step, int):  # it ended before its first step (a bad job file, ...)
        tail = log_tail(stage / CHILD_STDERR)
        return Outcome(job.key, "failed", codes, wall,
                       describe_failure("the cell's runner", code, tail), tail)
    tail = log_tail(stage / LOGS / f"{step}.stderr") or log_tail(stage / CHILD_STDERR)
    return Outcome(job.key, "failed", (*codes, code), wall,
                   describe_failure(f"command {step + 1}", code, tail), tail)


def _read_outcome(stage: Path) -> dict[str, Any]:
    try:
        record = json.loads((stage / OUTCOME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return record if isinstance(record, dict) else {}


def _running_log(stage: Path) -> Path:
    """The log of the step the child runs now (its own log before the first step)."""
    step = _read_outcome(stage).get("step")
    return stage / LOGS / f"{step}.stderr" if isinstance(step, int) else stage / CHILD_STDERR
