"""A sweep cell's steps, run in one process: the child side of the engine's one child command
``python -m compare.cell sweep STAGE`` (:mod:`compare.cell`).

The parent (:func:`compare.engine.supervise.execute`) writes the job into ``STAGE/job.json``
(:func:`write_job`) and starts that one child, locally or in a Ray task. The child runs the
cell's steps one after another in its own process (:func:`run_job`), each a library call
through the one run API (:func:`compare.engine.cell_runs.cell_steps`: ``train-rl``'s,
``solve-mfg``'s, ``evaluate-mfg``'s, the page's record; no command line parsed), found by the
command template it records; one interpreter start and one set of imports per cell. A step
``{python} -c CODE ARGS...`` that is none of the cell's own runs CODE as ``python -c`` would.
Each step's output (file descriptors 1 and 2, so a solver's C library output too) goes to
``logs/N.stdout|.stderr``. After the last step the child writes the completion marker
``cell.json`` last; when a step fails it writes why into :data:`OUTCOME` (a file, never parsed
from its output), which the parent reads.

The child's own output (:data:`CHILD_FILES`: what its supervisor captures while it runs, and
the outcome record) is never listed in the marker: it is still being written when the marker's
sizes and hashes are taken.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import importlib
import importlib.util
import json
import os
import platform
import signal
import sys
import time
import traceback
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from compare.engine.cell_runs import Step, cell_steps, concrete_args
from compare.engine.cells import MARKER, summary_problem
from compare.engine.hashing import file_list
from compare.engine.planning import PYTHON_PLACEHOLDER, Job, concrete
from compare.experiments import CELL_PLACEHOLDER, Budget, Cell
from mfg.runs.commandline import run_command
from mfg.runs.config import UserInputError
from mfg.runs.files import write_json
from mfg.runs.progress import set_quiet

MODULE = "compare.cell"
KIND = "sweep"
JOB = "job.json"
LOGS = "logs"
CHILD_STDOUT = f"{LOGS}/cell.stdout"
CHILD_STDERR = f"{LOGS}/cell.stderr"
OUTCOME = f"{LOGS}/outcome.json"
CHILD_FILES = (CHILD_STDOUT, CHILD_STDERR, OUTCOME)
STDERR_TAIL_CHARS = 4000
INTERRUPTED = 130  # what a command's run_command returns after Ctrl-C or SIGTERM


def sweep_argv(stage: Path, python: str = sys.executable) -> list[str]:
    """The one child command that runs the job of ``stage/job.json`` into ``stage``."""
    return [python, "-m", MODULE, KIND, str(stage)]


def write_job(job: Job, stage: Path) -> None:
    """The job as the child reads it: the cell (and the record its page draws), its budget
    and the command templates its steps record."""
    write_json(stage / JOB, {"format": 1, "cell": job.spec(), "record": job.cell.record,
                             "budget": dataclasses.asdict(job.budget),
                             "commands": [list(c) for c in job.commands]})


def job_steps(job: dict[str, Any]) -> dict[tuple[str, ...], Step]:
    """The cell's typed steps (:func:`compare.engine.cell_runs.cell_steps`) by the command
    template each records."""
    try:
        spec = job["cell"]
        cell = Cell(spec["experiment"], spec["method"], tuple(sorted(spec["settings"].items())),
                    spec["seed"], job.get("record"))
        budget = Budget(**job["budget"])
    except (KeyError, TypeError, AttributeError):
        raise UserInputError(f"{JOB}: no cell and budget to run (the parent writes them with"
                             " its commands)") from None
    steps = cell_steps(cell, budget)
    return {tuple(step.command(PYTHON_PLACEHOLDER)): step for step in steps}


def read_job(stage: Path) -> dict[str, Any]:
    """``stage/job.json``, checked to hold step templates; one-line error otherwise."""
    try:
        job = json.loads((stage / JOB).read_text(encoding="utf-8"))
        commands = job["commands"]
        if not all(isinstance(c, list) and all(isinstance(a, str) for a in c) for c in commands):
            raise TypeError(commands)
    except FileNotFoundError:
        raise UserInputError(f"{str(stage / JOB)!r} does not exist: the parent writes it"
                             " before it starts the cell") from None
    except (OSError, ValueError, TypeError, KeyError):
        raise UserInputError(f"{str(stage / JOB)!r} is not a job file (JSON with a"
                             " 'commands' list of argument lists)") from None
    for i, command in enumerate(commands):
        if len(command) < 3 or command[0] != PYTHON_PLACEHOLDER or command[1] not in ("-m", "-c"):
            raise UserInputError(f"{JOB}: commands[{i}] = {command[:3]!r}... is not allowed:"
                                 f" expected [{PYTHON_PLACEHOLDER!r}, '-m' or '-c', ...]")
    return job


def run_job(stage: Path) -> int:
    """Run the job's steps into ``stage``; write the marker last when all of them exit 0, the
    failure into :data:`OUTCOME` otherwise. Returns 0, 1 (a step failed) or 130 (stopped)."""
    job = read_job(stage)
    typed = job_steps(job)
    (stage / LOGS).mkdir(exist_ok=True)
    started, t0 = utc_now(), time.perf_counter()
    codes: list[int] = []
    for i, template in enumerate(job["commands"]):
        write_json(stage / OUTCOME, {"step": i, "returncodes": codes})
        logs = stage / LOGS / f"{i}.stdout", stage / LOGS / f"{i}.stderr"
        step = typed.get(tuple(template))
        codes.append(call_step(step, stage, *logs) if step is not None else
                     run_step(concrete(template, stage, sys.executable), *logs))
        if codes[-1] == INTERRUPTED:
            raise KeyboardInterrupt  # the step was stopped: so is the cell (no marker)
        if codes[-1] != 0:
            tail = log_tail(stage / LOGS / f"{i}.stderr")
            return _failed(stage, codes, describe_failure(f"command {i + 1}", codes[-1], tail),
                           tail)
    problem = summary_problem(stage)
    if problem:
        return _failed(stage, codes, problem, "")
    write_json(stage / MARKER, {
        **{k: job[k] for k in ("cell", "budget", "commands")}, "format": 2,
        "child": sweep_argv(Path(CELL_PLACEHOLDER), PYTHON_PLACEHOLDER), "returncodes": codes,
        "command_python": sys.executable, "host": platform.node(), "started": started,
        "finished": utc_now(), "wall_time_s": time.perf_counter() - t0,
        "files": file_list(stage, exclude=(MARKER, *CHILD_FILES)),
    })
    return 0


def _failed(stage: Path, codes: list[int], error: str, tail: str) -> int:
    write_json(stage / OUTCOME, {"step": len(codes) - 1, "returncodes": codes, "error": error,
                                 "stderr_tail": tail})
    return 1


def call_step(step: Step, stage: Path, stdout: Path, stderr: Path) -> int:
    """One of the cell's steps in this process, its output into ``stdout``/``stderr``: its
    library call under its command's rules (:func:`mfg.runs.commandline.run_command`: a bad
    input one line and exit 2, a stop 130), with ``sys.argv`` its command line as ``python -m``
    sets it (the folders it writes record it, ``command.json``); its exit code."""
    args = concrete_args(step.args, stage)
    spec = importlib.util.find_spec(step.module)
    origin = spec.origin if spec is not None and spec.origin else step.module

    def call(_: object) -> int:
        set_quiet(step.quiet)  # the command line's --no-progress, where it has one
        code = step.call(stage, args)
        return 0 if code is None else code

    with redirected(stdout, stderr), _argv([origin, *args]):
        try:
            return run_command(call, step.prog)
        except KeyboardInterrupt:
            raise
        except Exception:  # a step's bug fails its cell, as an uncaught error fails python
            traceback.print_exc()
            return 1


def run_step(argv: Sequence[str], stdout: Path, stderr: Path) -> int:
    """A step that is none of the cell's own (``python -c CODE ARGS``, as a test's failing
    step) in this process, its output into ``stdout``/``stderr``; its exit code. A module
    command that is not one of the cell's steps is refused: our commands run as library calls
    (:func:`call_step`), never through their command line."""
    _, flag, target, *args = argv
    with redirected(stdout, stderr):
        try:
            if flag == "-m":
                print(f"{MODULE}: python -m {target} is not a step of this cell", file=sys.stderr)
                return 2
            with _argv(["-c", *args]):
                exec(compile(target, "<string>", "exec"), {"__name__": "__main__"})  # noqa: S102
            return 0
        except SystemExit as exc:
            return _exit_code(exc.code)
        except KeyboardInterrupt:
            raise
        except Exception:  # a step's bug fails its cell, as an uncaught error fails python
            traceback.print_exc()
            return 1


def _exit_code(code: object) -> int:
    """What ``sys.exit(code)`` makes the exit status (None 0, an int itself, else 1)."""
    if code is None:
        return 0
    return code if isinstance(code, int) else 1


@contextlib.contextmanager
def _argv(argv: list[str]) -> Iterator[None]:
    old = sys.argv
    sys.argv = argv
    try:
        yield
    finally:
        sys.argv = old


@contextlib.contextmanager
def redirected(stdout: Path, stderr: Path) -> Iterator[None]:
    """File descriptors 1 and 2 into the two files while the step runs (C libraries such as a
    solver's print there too, past ``sys.stdout``), then back."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    try:
        with open(stdout, "wb") as out, open(stderr, "wb") as err:
            os.dup2(out.fileno(), 1)
            os.dup2(err.fileno(), 2)
            try:
                yield
            finally:
                sys.stdout.flush()
                sys.stderr.flush()
                os.dup2(saved[0], 1)
                os.dup2(saved[1], 2)
    finally:
        os.close(saved[0])
        os.close(saved[1])


def describe_failure(what: str, code: int, tail: str) -> str:
    """``WHAT exit code C: last line`` (or ``killed by SIGNAME``); ``what`` is e.g.
    ``command 2`` (the steps counted from 1)."""
    how = (f"killed by {signal.Signals(-code).name}" if code < 0 and -code in
           signal.valid_signals() else f"exit code {code}")
    last = last_line(tail)
    return f"{what} {how}" + (f": {last}" if last else "")


def last_line(text: str) -> str:
    """The last non-blank line of ``text`` (a log's tail), stripped; ``""`` if none."""
    return next((line.strip() for line in reversed(text.splitlines()) if line.strip()), "")


def log_tail(path: Path) -> str:
    """The last :data:`STDERR_TAIL_CHARS` of a log (``""`` when it does not exist)."""
    try:
        with open(path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            fh.seek(max(0, fh.tell() - STDERR_TAIL_CHARS))
            return fh.read().decode("utf-8", errors="replace")
    except OSError:
        return ""


def utc_now() -> str:
    """The current UTC time, ISO 8601 to the second."""
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
