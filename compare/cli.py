"""``mfaoi-compare``: the MFG equilibrium against the simulator and the learners.

Subcommands:

- ``evaluate-mfg --solution DIR``: run the equilibrium feedback v* with the continuum polling
  rule as a controller in the simulator, over seeded episodes with common random numbers, and
  write the same evaluation folder as ``train-rl`` (``episodes.csv``, ``summary.json``, …).
- ``report [EXPERIMENT.toml ...] --budget tiny|small|file``: run or resume the experiments and
  write Markdown reports with figures and tables (see compare.pages.report_cli).
- ``seeds PLAN.toml --out DIR [--budget NAME]``: every method of a plan over training seeds,
  evaluated on the same common-random-number episodes: IQM and bootstrap CIs, probability of
  improvement, paired CIs, a marl-eval JSON (see compare.seeds.cli).
- ``claims DIR [DIR ...]``: every claim of the paper tested over the runs of experiment folders
  (seeds folders and sweeps), with a verdict and a CI each (see compare.pages.claims,
  compare.pages.claims_cli, compare.records).
- ``figures DIR [DIR ...]``: the paper's Fig. 3a, 3b and 4 over training seeds from seeds
  folders and sweeps at several scenarios (see compare.pages.figures_cli).
- ``density --solution DIR --policy NAME``: bin the UAV positions of a policy run in the
  simulator on the PDE's grid and compare them with m(x, t): L1 and Wasserstein-1 over time,
  heat maps side by side, a one-line verdict.
- ``certify --solution DIR``: ε-Nash certificates for finite swarms, one UAV deviating from
  the MFG policy (see compare.certify.certificates, compare.certify.cli).

This module is the table of subcommands: each lives in its own module (its parser and its
``cmd_*``), listed in :func:`subcommands`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import Any

from compare.certify.cli import add_certify_parser, cmd_certify
from compare.evaluation import shard_cli
from compare.evaluation.density_cli import add_density_parser, cmd_density
from compare.evaluation.evaluate_cli import add_evaluate_mfg_parser, cmd_evaluate_mfg
from compare.pages.claims_cli import add_claims_parser, cmd_claims
from compare.pages.figures_cli import add_figures_parser, cmd_figures
from compare.pages.report_cli import add_report_parser, cmd_report
from compare.seeds.cli import add_seeds_parser, cmd_seeds
from mfg.runs.commandline import Parser, run_command
from mfg.runs.results import set_command

PROG = "mfaoi-compare"


Subcommand = tuple[Callable[[Any], None], Callable[[argparse.Namespace], int]]


def subcommands() -> dict[str, Subcommand]:
    """Every subcommand by name: the function that adds its parser and the one that runs it,
    in the order ``--help`` lists them."""
    return {"evaluate-mfg": (add_evaluate_mfg_parser, cmd_evaluate_mfg),
            "density": (add_density_parser, cmd_density),
            "evaluate-sharded": (shard_cli.add_parser, shard_cli.cmd_evaluate_sharded),
            "report": (add_report_parser, cmd_report),
            "seeds": (add_seeds_parser, cmd_seeds),
            "claims": (add_claims_parser, cmd_claims),
            "figures": (add_figures_parser, cmd_figures),
            "certify": (add_certify_parser, cmd_certify)}


def build_parser() -> Parser:
    """The ``mfaoi-compare`` argument parser and its subcommands."""
    p = Parser(prog=PROG, description=__doc__.split("\n\n")[0],
               formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)
    for add_parser, _ in subcommands().values():
        add_parser(sub)
    return p


def _main(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    set_command(f"{PROG} {args.command}")  # each subcommand's folders are its own
    _, run = subcommands()[args.command]
    return run(args)


def main(argv: Sequence[str] | None = None) -> int:
    """The ``mfaoi-compare`` entry point: exit 0, 2 on bad input (one line, nothing written), 130
    when interrupted."""
    return run_command(_main, PROG, argv)


if __name__ == "__main__":
    sys.exit(main())
