"""Long-lived worker processes of the local backend: each runs cell after cell in its own
process (``python -m compare.cell worker``), so that the interpreter, torch, numba's cached
kernels and the solver's compiled CasADi kernel are loaded once per worker instead of once per
cell (a ``report --budget tiny`` cell was mostly that start-up).

The parent side is :class:`WorkerPool` (one idle worker per free slot, a new one started where
none is idle or the last one died); the child side is :func:`serve`. The protocol is one JSON
line per cell each way: ``{"stage": DIR}`` in (the parent wrote ``DIR/job.json``), ``{"code":
N}`` back once :func:`compare.engine.steps.run_job` has run the job into ``DIR`` (its marker
last), with the cell's own output in ``DIR/logs/cell.stdout|.stderr`` as a one-cell child's.
A worker that dies during a cell (a signal, a crash) answers with its exit status instead: the
cell fails as a killed child's did and the next cell gets a fresh worker. The supervisor owns
every worker's process group, so a stop kills them as it killed one-cell children.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import IO

from compare.engine.messages import say
from compare.engine.steps import (
    CHILD_STDERR,
    CHILD_STDOUT,
    LOGS,
    last_line,
    log_tail,
    redirected,
    run_job,
)
from compare.engine.supervise import HEARTBEAT_S, Supervisor
from mfg.runs.config import UserInputError
from mfg.runs.progress import duration, plain_interval

MODULE = "compare.cell"
KIND = "worker"


def worker_argv(python: str = sys.executable) -> list[str]:
    """The command of one worker process."""
    return [python, "-m", MODULE, KIND]


# --- the child ------------------------------------------------------------------------------

def serve() -> int:
    """Run the cells whose stages arrive on standard input, one JSON line each, and answer each
    with its exit code on standard output. Both streams are moved off file descriptors 0 and 1
    first, so that nothing a cell prints or reads can reach the protocol."""
    requests = os.fdopen(os.dup(0), "r", encoding="utf-8")
    replies = os.fdopen(os.dup(1), "w", encoding="utf-8", buffering=1)
    devnull = os.open(os.devnull, os.O_RDWR)
    os.dup2(devnull, 0)
    os.dup2(devnull, 1)
    for line in requests:
        stage = Path(json.loads(line)["stage"])
        replies.write(json.dumps({"code": run_cell(stage)}) + "\n")
    return 0


def run_cell(stage: Path) -> int:
    """One cell's job into ``stage``, its output into the stage's child logs; its exit code as
    the one-cell child ``python -m compare.cell sweep STAGE`` would give it (Ctrl-C and SIGTERM
    stop the worker as they stopped that child)."""
    (stage / LOGS).mkdir(exist_ok=True)
    with redirected(stage / CHILD_STDOUT, stage / CHILD_STDERR):
        try:
            return run_job(stage)
        except UserInputError as exc:
            print(f"python -m {MODULE}: error: {exc}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            raise
        except Exception:  # the runner's own bug fails this cell, as it failed a child
            traceback.print_exc()
            return 1


# --- the parent -----------------------------------------------------------------------------

class Worker:
    """One worker process under a supervisor (``start`` registers it, so that a stop kills its
    process group); :meth:`run` gives it one cell."""

    def __init__(self, sup: Supervisor, python: str) -> None:
        self._sup = sup
        self._log: IO[bytes] = tempfile.TemporaryFile()  # its output outside any cell
        self.proc = sup.spawn(worker_argv(python), stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, stderr=self._log)
        self._buffer = b""

    @property
    def alive(self) -> bool:
        """Whether the worker process is still running."""
        return self.proc is not None and self.proc.poll() is None

    def run(self, stage: Path, label: str, progress: Callable[[], Path]) -> int:
        """The cell in ``stage``: its exit code, or the worker's exit status (minus the signal)
        when it died during the cell (what it printed outside the cell goes into the stage's
        child log)."""
        if self.proc is None:  # the supervisor is stopping: nothing starts
            return -signal.SIGTERM
        assert self.proc.stdin is not None
        try:
            self.proc.stdin.write((json.dumps({"stage": str(stage)}) + "\n").encode())
            self.proc.stdin.flush()
        except OSError:
            pass  # it died before the request: its exit status below
        line = self._reply(label, progress)
        if line is not None:
            return int(json.loads(line)["code"])
        code = self._end()
        self._log.seek(0)
        with open(stage / CHILD_STDERR, "ab") as err:
            err.write(self._log.read()[-4000:])
        return code

    def _end(self) -> int:
        """Close the pipes, reap the process and untrack it (its process group id may be
        reused once it is gone); its exit status."""
        assert self.proc is not None
        for stream in (self.proc.stdin, self.proc.stdout):
            with contextlib.suppress(OSError):
                stream.close()
        code = self.proc.wait()
        self._sup.forget(self.proc)
        return code

    def _reply(self, label: str, progress: Callable[[], Path]) -> str | None:
        """The worker's next line, or None at its end; a progress line at intervals meanwhile."""
        assert self.proc is not None and self.proc.stdout is not None
        fd, start, interval = self.proc.stdout.fileno(), time.monotonic(), plain_interval(
            HEARTBEAT_S)
        while b"\n" not in self._buffer:
            ready, _, _ = select.select([fd], [], [], interval if interval > 0 else None)
            if not ready:
                tail = last_line(log_tail(progress()))
                say(f"{label}: still running, {duration(time.monotonic() - start)}"
                    + (f" ({tail})" if tail else ""))
                continue
            chunk = os.read(fd, 65536)
            if not chunk:
                return None
            self._buffer += chunk
        line, _, self._buffer = self._buffer.partition(b"\n")
        return line.decode()

    def close(self) -> None:
        """End the worker (it exits at the end of its input) and reap it."""
        if self.proc is not None:
            self._end()
        self._log.close()


class WorkerPool:
    """Idle workers for the local backend's threads: :meth:`run` takes one (or starts one) for
    a cell and gives it back afterwards if it is still alive; :meth:`close` ends them all."""

    def __init__(self, sup: Supervisor, python: str = sys.executable) -> None:
        self._sup, self._python = sup, python
        self._idle: list[Worker] = []
        self._all: list[Worker] = []
        self._lock = threading.Lock()
        # Workers are started from this one thread, which lives as long as the pool: a child
        # learns its parent's death from the death of the thread that started it
        # (mfg.runs.parent), and the backends' threads end with each sweep.
        self._starter = ThreadPoolExecutor(max_workers=1, thread_name_prefix="worker-start")

    def run(self, stage: Path, label: str, progress: Callable[[], Path]) -> int:
        """The cell in ``stage`` on an idle worker, or on a new one."""
        with self._lock:
            while self._idle and not self._idle[-1].alive:
                self._idle.pop().close()
            worker = self._idle.pop() if self._idle else None
        if worker is None:
            worker = self._starter.submit(Worker, self._sup, self._python).result()
            with self._lock:
                self._all.append(worker)
        code = worker.run(stage, label, progress)
        if worker.alive:
            with self._lock:
                self._idle.append(worker)
        return code

    def close(self) -> None:
        """End every worker and the thread that starts them."""
        with self._lock:
            workers, self._idle, self._all = self._all, [], []
        for worker in workers:
            worker.close()
        self._starter.shutdown(wait=True)


class LocalWorkers:
    """The local backend's supervisor and its pool of workers, kept between sweeps while open
    (``mfaoi-compare report`` runs every experiment's cells on the same workers):
    ``with LocalWorkers() as local: run_sweep(..., local=local)``."""

    def __init__(self) -> None:
        self.supervisor = Supervisor()
        self.pool = WorkerPool(self.supervisor)

    def __enter__(self) -> LocalWorkers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.pool.close()
