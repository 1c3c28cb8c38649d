"""The one child command of the experiment engine's workers: ``python -m compare.cell KIND ...``.

A worker (a local long-lived worker process, or a Ray task) runs cells through this command,
whatever pipeline planned it; each kind of cell is one entry of :data:`FORMS`:

- ``sweep STAGE``: one cell of a grid sweep, the job its parent wrote into ``STAGE/job.json``:
  its steps (``train-rl``, ``solve-mfg``, ``evaluate-mfg``, the page's simulation) called in
  this process one after another by :func:`compare.engine.steps.run_job`, the marker
  ``STAGE/cell.json`` last;
- ``worker``: the local backend's long-lived worker (:mod:`compare.engine.workers`): sweep
  cells one after another, each stage read as one JSON line on standard input and run as
  ``sweep STAGE`` runs it, its exit code answered on standard output;
- ``seeds OUT METHOD SEED``: one (method, seed) run of the seeds plan ``OUT/plan.toml``,
  trained and evaluated in this process by :func:`compare.seeds.cells.run_cell` into
  ``OUT/cells/METHOD__episodes=N__seed=K/`` (its ``result.json`` last);
- ``certify WORK LAYOUT SIZE``: one (layout, I) cell of the certify run in ``WORK`` (its
  ``run.json``), made in this process by :func:`compare.certify.cells.make_cell` into
  ``WORK/cells/LAYOUT_ISIZE.json``.

It runs under :func:`mfg.runs.commandline.run_command`: SIGTERM from the worker's supervisor
becomes ``KeyboardInterrupt``, so a learner writes its checkpoint before it exits, and bad
arguments are one line and exit 2.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from compare.engine.steps import KIND as SWEEP
from compare.engine.steps import run_job
from compare.engine.workers import KIND as WORKER
from compare.engine.workers import serve
from mfg.runs.config import UserInputError
from mfg.runs.results import set_command

MODULE = "compare.cell"
SEEDS = "seeds"
CERTIFY = "certify"


def seeds_argv(out: Path, name: str, seed: int, python: str = sys.executable) -> list[str]:
    """The command that trains and evaluates one run of the plan ``out/plan.toml`` into
    ``out``."""
    return [python, "-m", MODULE, SEEDS, str(out), name, str(seed)]


def _seeds(args: Sequence[str]) -> int:
    if len(args) != 3 or not args[2].isdigit():
        raise UserInputError(f"usage: python -m {MODULE} {SEEDS} OUT METHOD SEED")
    # Imported here, not at the top: the seeds code imports torch (seconds of every child's
    # start), which a sweep cell of heuristics never needs.
    from compare.seeds.cells import run_cell
    from compare.seeds.plan import load_plan

    # its folders are the seeds command's; it ends with its supervisor (run_command's rule)
    set_command("mfaoi-compare seeds")
    out, name, seed = Path(args[0]), args[1], int(args[2])
    plan = load_plan(out / "plan.toml")
    if name not in plan.methods or seed not in plan.seeds_for(name):
        raise UserInputError(f"{name} seed {seed} is not a run of {out / 'plan.toml'}")
    run_cell(plan, name, seed, out, lambda line: print(line, flush=True))
    return 0


def certify_argv(work: Path, layout: str, size: int, python: str = sys.executable
                 ) -> list[str]:
    """The engine's child command that makes one cell into ``work``."""
    return [python, "-m", MODULE, CERTIFY, str(work), layout, str(size)]


def _certify(args: Sequence[str]) -> int:
    if len(args) != 3 or not args[2].isdigit():
        raise UserInputError(f"usage: python -m {MODULE} {CERTIFY} WORK LAYOUT SIZE")
    from compare.certify.cells import cell_path, make_cell  # torch: not for a sweep's worker
    from mfg.runs.results import read_json, write_json

    set_command("mfaoi-compare certify")  # its files are the certify command's
    work, layout, size = Path(args[0]), args[1], int(args[2])
    run = read_json(work / "run.json", "run file", ("solution", "overrides", "seed"))
    cell = make_cell(run, Path(run["solution"]), layout, size,
                     lambda msg: print(f"certify {layout} I={size}: {msg}", flush=True))
    write_json(cell_path(work, layout, size), cell)
    return 0


def _sweep(args: Sequence[str]) -> int:
    if len(args) != 1:
        raise UserInputError(f"usage: python -m {MODULE} {SWEEP} STAGE")
    return run_job(Path(args[0]))


def _worker(args: Sequence[str]) -> int:
    if args:
        raise UserInputError(f"usage: python -m {MODULE} {WORKER}: it reads its cells' stages"
                             " on standard input")
    return serve()


FORMS: dict[str, Callable[[Sequence[str]], int]] = {SEEDS: _seeds, SWEEP: _sweep,
                                                    WORKER: _worker, CERTIFY: _certify}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the one cell that the arguments name (``KIND ARGS...``, a kind of :data:`FORMS`)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] not in FORMS:
        raise UserInputError(f"usage: python -m {MODULE} KIND ARGS...: KIND is one of"
                             f" {', '.join(FORMS)}")
    return FORMS[args[0]](args[1:])


if __name__ == "__main__":
    from mfg.runs.commandline import run_command

    sys.exit(run_command(main, f"python -m {MODULE}"))
