"""Subprocess supervision: running one cell's commands as child processes, each in its own
process group, so that a stop kills every one of them (children of children included), and
writing the cell's completion marker last."""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import os
import platform
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from compare.sweep.cells import MARKER, summary_problem
from compare.sweep.hashing import file_list
from compare.sweep.messages import say
from compare.sweep.planning import Job, concrete
from mfg.runs.parent import child_env
from mfg.runs.progress import duration, plain_interval
from mfg.runs.results import write_json

STDERR_TAIL_CHARS = 4000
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

    def run(self, argv: list[str], stdout: Path, stderr: Path, label: str = "") -> int:
        """Run one command in its own process group, its output into ``stdout``/``stderr``;
        returns its exit code (minus the signal when killed). After :meth:`stop` nothing starts.
        While it runs, a line every :data:`HEARTBEAT_S` says so (``label``: which cell), with
        its log's last line: a learner cell runs for minutes without a word of its own."""
        with open(stdout, "wb") as out, open(stderr, "wb") as err:
            with self._lock:
                if self.stopping:
                    return -signal.SIGTERM
                # child_env: the child stops when this process dies (mfg.runs.parent)
                proc = subprocess.Popen(argv, stdout=out, stderr=err, stdin=subprocess.DEVNULL,
                                        start_new_session=True, env=child_env())
                self._procs.add(proc)
            try:
                return _wait_saying(proc, label, stderr)
            except BaseException:  # Ctrl-C or a Ray cancel inside this thread
                _kill_groups([proc], self.grace_s)
                raise
            finally:
                with self._lock:
                    self._procs.discard(proc)

    def stop(self) -> None:
        """Kill every running command's process group and start no more."""
        with self._lock:
            self.stopping = True
            procs = list(self._procs)
        _kill_groups(procs, self.grace_s)


def _wait_saying(proc: subprocess.Popen, label: str, stderr: Path) -> int:
    """``proc.wait()``, with a progress line at intervals while it runs."""
    start = time.monotonic()
    interval = plain_interval(HEARTBEAT_S)
    while True:
        try:
            return proc.wait(timeout=interval if label and interval > 0 else None)
        except subprocess.TimeoutExpired:
            tail = last_line(_tail(stderr)) if stderr.is_file() else ""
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


def execute(job: Job, stage: Path, sup: Supervisor, python: str = sys.executable) -> Outcome:
    """Run the job's commands into ``stage``; on success write the marker ``cell.json`` last."""
    logs = stage / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    started, t0 = utc_now(), time.perf_counter()
    codes: list[int] = []
    for i, template in enumerate(job.commands):
        err = logs / f"{i}.stderr"
        codes.append(sup.run(concrete(template, stage, python), logs / f"{i}.stdout", err,
                             label=job.key))
        if codes[-1] != 0:
            wall = time.perf_counter() - t0
            if sup.stopping:
                return Outcome(job.key, "interrupted", tuple(codes), wall)
            tail = _tail(err)
            return Outcome(job.key, "failed", tuple(codes), wall,
                           _describe_failure(i, codes[-1], tail), tail)
    wall = time.perf_counter() - t0
    problem = summary_problem(stage)
    if problem:
        return Outcome(job.key, "failed", tuple(codes), wall, problem)
    write_json(stage / MARKER, {
        "format": 1, "cell": job.spec(), "budget": dataclasses.asdict(job.budget),
        "commands": [list(c) for c in job.commands],
        "returncodes": codes, "command_python": python, "host": platform.node(),
        "started": started, "finished": utc_now(), "wall_time_s": wall,
        "files": file_list(stage, exclude=MARKER),
    })
    return Outcome(job.key, "done", tuple(codes), wall)


def _describe_failure(index: int, code: int, tail: str) -> str:
    how = (f"killed by {signal.Signals(-code).name}" if code < 0 and -code in
           signal.valid_signals() else f"exit code {code}")
    last = last_line(tail)
    return f"command {index + 1} {how}" + (f": {last}" if last else "")


def last_line(text: str) -> str:
    """The last non-blank line of ``text`` (a log's tail), stripped; ``""`` if none."""
    return next((line.strip() for line in reversed(text.splitlines()) if line.strip()), "")


def _tail(path: Path) -> str:
    with open(path, "rb") as fh:
        fh.seek(0, os.SEEK_END)
        fh.seek(max(0, fh.tell() - STDERR_TAIL_CHARS))
        return fh.read().decode("utf-8", errors="replace")


def utc_now() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
