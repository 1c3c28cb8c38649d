"""The command that writes one record of a cell, ``python -m compare.simulations RECORD
--cell DIR --method NAME [--episodes K]``: it parses and checks the command line, then calls
the simulations of :mod:`compare.evaluation.page_records`."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from compare.evaluation import page_records
from compare.evaluation.page_records import (
    DENSITY_EPISODES,
    PROG,
)
from mfg.runs.commandline import Parser, run_command
from mfg.runs.config import UserInputError

DESCRIPTION = page_records.__doc__.split("\n\n")[0].replace("\n", " ")  # the records' summary


def _parser() -> argparse.ArgumentParser:
    p = Parser(prog=PROG, description=DESCRIPTION)
    p.add_argument("record", choices=("trajectory", "positions", "consistency"))
    p.add_argument("--cell", required=True, metavar="DIR", help="the cell's folder")
    p.add_argument("--method", required=True, help="the cell's method")
    p.add_argument("--episodes", type=int, default=DENSITY_EPISODES,
                   help="seeded episodes (positions; consistency: per swarm size)")
    return p


def _main(argv: Sequence[str] | None) -> int:
    from rl.methods import METHODS

    args = _parser().parse_args(argv)
    cell = Path(args.cell)
    if args.method not in METHODS:
        raise UserInputError(f"--method {args.method!r} is not allowed: expected one of"
                             f" {', '.join(METHODS)}")
    if args.episodes < 2:
        raise UserInputError(f"--episodes = {args.episodes} is out of range: allowed [2, inf]")
    if not (cell / "run").is_dir():
        raise UserInputError(f"--cell {args.cell!r} holds no run/ folder")
    if args.record == "consistency" and args.method != "mfg":
        raise UserInputError("consistency: --method must be mfg (it checks a solved PDE)")
    page_records.write_record(cell, args.record, args.method, args.episodes)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Write one record into a cell folder: exit 0, 2 on bad input (one line)."""
    return run_command(_main, PROG, argv)
