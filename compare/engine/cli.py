"""``mfaoi-sweep``: run every cell of an experiment file and merge the results into one table
(the command line of :mod:`compare.engine`; the work is :func:`compare.engine.runner.run_sweep`).

    mfaoi-sweep experiments/tiny.toml --out results/tiny [--workers N]
    mfaoi-sweep experiments/fig3a.toml --out results/fig3a --backend ray --ray-address auto
    mfaoi-sweep experiments/seeds/uavs5.toml --budget here --out results/seeds_uavs5

A seeds plan (a file without ``figure``, ``experiments/seeds/*.toml``; :func:`compare.spec.form_of`
tells) runs as ``mfaoi-compare seeds`` runs it, on the same scheduler and lock (:func:`run_plan`).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from compare.engine.messages import PROG
from compare.engine.runner import RunOptions, cell_states, open_sweep, run_sweep
from compare.engine.schedule import BACKENDS
from compare.engine.table import counts
from compare.spec import SEEDS, form_of, load_spec
from mfg.runs.commandline import WORKERS, Parser, add_backend_options, run_command
from mfg.runs.config import UserInputError


@dataclass(frozen=True)
class Options:
    """The parsed command line: which sweep (file, folder, overrides) and how to run it."""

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


def build_parser() -> Parser:
    """The ``mfaoi-sweep`` argument parser."""
    p = Parser(prog=PROG, description="Run every cell of an experiment file (resumable) and"
               " merge the results into DIR/results.csv and DIR/results.json.")
    p.add_argument("experiment", metavar="EXPERIMENT.toml")
    p.add_argument("--out", required=True, metavar="DIR", help="sweep folder (resumed if it"
                   " exists)")
    add_backend_options(p, BACKENDS, "cells at a time (local); CPUs of the local Ray instance"
                        f" (ray without --ray-address). Default {WORKERS}, as every command's")
    p.add_argument("--train-episodes", type=int, metavar="N", help="override the budget")
    p.add_argument("--eval-episodes", type=int, metavar="K", help="override the budget")
    p.add_argument("--seeds", metavar="S,S,...", help="override the seeds with this list, e.g."
                   " 0,1,2, as the file's seeds = [...] (report and seeds take the first N"
                   " with --num-seeds N, as here)")
    p.add_argument("--num-seeds", type=int, metavar="N",
                   help="run only the file's first N seeds (as report and seeds do)")
    p.add_argument("--only-missing", action="store_true", help="run only cells never tried:"
                   " keep recorded failures instead of retrying them")
    p.add_argument("--dry-run", action="store_true", help="print each cell's state and exit")
    p.add_argument("--cpus-per-cell", type=float, default=1.0, metavar="C",
                   help="CPUs each Ray task declares (default 1)")
    p.add_argument("--gpus-per-cell", type=float, default=0.0, metavar="G",
                   help="GPUs each learner/mfg Ray task declares (default 0; heuristics 0)")
    for option in PLAN_OPTIONS:
        docs = {"nargs": "?", "const": ""} if option == "--docs" else {}  # given: not None
        p.add_argument(option, **docs, help="a seeds plan only: as mfaoi-compare seeds "
                       + option)
    return p


# A seeds plan (experiments/seeds/*.toml) given to mfaoi-sweep runs as ``mfaoi-compare seeds``
# does, on the same engine: these options are that command's (its --help says what they do).
PLAN_OPTIONS = ("--budget", "--methods", "--docs")
SWEEP_ONLY = ("--seeds", "--only-missing", "--dry-run", "--cpus-per-cell", "--gpus-per-cell")


def run_plan(argv: Sequence[str]) -> int:
    """``mfaoi-sweep PLAN.toml --out DIR ...``: the seeds plan run by ``mfaoi-compare seeds``
    with the same arguments (its options; a grid-only option is refused, one line)."""
    from compare.seeds.cli import add_seeds_parser, cmd_seeds  # only a plan needs the seeds code

    given = [a.split("=", 1)[0] for a in argv if a.startswith("--")]
    refused = [o for o in SWEEP_ONLY if o in given]
    if refused:
        raise UserInputError(f"{refused[0]} is an option of grid experiment files; a seeds plan"
                             " takes --num-seeds N, --methods, --budget NAME (see mfaoi-compare"
                             " seeds --help)")
    parser = Parser(prog=PROG)
    add_seeds_parser(parser.add_subparsers(dest="command"))
    return cmd_seeds(parser.parse_args(["seeds", *argv]))


def parse_options(argv: Sequence[str] | None) -> Options:
    """The command line, checked: a bad value is a one-line error (exit 2)."""
    a = build_parser().parse_args(argv)
    for name in ("workers", "train_episodes", "eval_episodes"):
        value = getattr(a, name)
        if value is not None and value < 1:
            raise UserInputError(f"--{name.replace('_', '-')} = {value} is out of range:"
                                 " allowed [1, inf]")
    # written as `not (...)`: a NaN fails every comparison, so `nan <= 0` would pass it
    if not (math.isfinite(a.cpus_per_cell) and a.cpus_per_cell > 0):
        raise UserInputError(f"--cpus-per-cell = {a.cpus_per_cell} is out of range: allowed"
                             " (0, inf), a finite number")
    if not (math.isfinite(a.gpus_per_cell) and a.gpus_per_cell >= 0):
        raise UserInputError(f"--gpus-per-cell = {a.gpus_per_cell} is out of range: allowed"
                             " [0, inf), a finite number")
    if a.ray_address and a.backend != "ray":
        raise UserInputError("--ray-address needs --backend ray")
    seeds = parse_seeds(a.seeds)
    if a.num_seeds is not None:
        seeds = first_seeds(Path(a.experiment), a.num_seeds, given=seeds is not None)
    return Options(Path(a.experiment), Path(a.out), a.backend, a.workers, a.ray_address,
                   (a.train_episodes, a.eval_episodes), seeds, a.only_missing,
                   a.dry_run, a.cpus_per_cell, a.gpus_per_cell)


def first_seeds(experiment: Path, n: int, given: bool) -> tuple[int, ...]:
    """``--num-seeds N``: the experiment file's first N seeds (the same option as report's and
    seeds'); refused beside a ``--seeds`` list or beyond the file's seeds."""
    if given:
        raise UserInputError("--num-seeds and --seeds: give one (the first N, or a list)")
    seeds = load_spec(experiment).grid_file(PROG).seeds
    if not 1 <= n <= len(seeds):
        raise UserInputError(f"--num-seeds = {n} is out of range: {experiment} lists"
                             f" {len(seeds)} seeds, allowed [1, {len(seeds)}]")
    return seeds[:n]


def parse_seeds(text: str | None) -> tuple[int, ...] | None:
    """``--seeds 0,1,2`` as a tuple (None when not given); refuses repeats."""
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
    args = list(sys.argv[1:] if argv is None else argv)
    parsed = build_parser().parse_args(args)
    if form_of(parsed.experiment) == SEEDS:  # one reader decides (compare.spec)
        return run_plan(args)
    plan_only = [o for o in PLAN_OPTIONS if getattr(parsed, o[2:]) is not None]
    if plan_only:
        raise UserInputError(f"{plan_only[0]} is an option of seeds plans"
                             f" (experiments/seeds/*.toml); {parsed.experiment} is a grid"
                             " experiment file")
    opts = parse_options(args)
    sweep = open_sweep(opts.experiment, opts.out, seeds=opts.seeds,
                       train_episodes=opts.budget_override[0],
                       eval_episodes=opts.budget_override[1],
                       cpus_per_cell=opts.cpus_per_cell, gpus_per_cell=opts.gpus_per_cell)
    if opts.dry_run:
        for key, what in cell_states(sweep):
            print(f"{key}\t{what}")
        return 0
    options = RunOptions(opts.backend, opts.workers, opts.ray_address, opts.only_missing)
    rows = run_sweep(sweep, options, [PROG, *(sys.argv[1:] if argv is None else argv)])
    n = counts(rows)
    print(f"{PROG}: {n['done']} done, {n['failed']} failed, {n['missing']} missing of"
          f" {len(rows)} cells -> {sweep.folder.root / 'results.csv'}", file=sys.stderr)
    return 0 if n["done"] == len(rows) else 1


def main(argv: Sequence[str] | None = None) -> int:
    """Exit 0 when every cell is done, 1 when some failed or are missing, 2 on bad input,
    130 when interrupted (Ctrl-C or SIGTERM: the running cells' processes are killed)."""
    return run_command(_main, PROG, argv)


if __name__ == "__main__":
    sys.exit(main())
