"""``solve-mfg``: the mean-field equilibrium (Nash), the cooperative optimum, or both.

Writes DIR/solution.npz (x, y, t, m, vx, vy, u, aoi, sensors: :mod:`mfg.solution_file`),
DIR/summary.json, the resolved config, seed and versions, and figures (density snapshots with
sensors, velocity field, AoI over time, convergence history). The folder appears only when the
run finished.
"""

from __future__ import annotations

import os

# One BLAS thread: the sensor-coupling products are small matrix-vector products, which a
# multi-threaded OpenBLAS ran 7x slower on a shared 2-core machine. Set before numpy loads;
# an explicit OPENBLAS_NUM_THREADS in the environment wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import sys
from collections.abc import Sequence

from mfg.runs.commandline import (
    Parser,
    add_config_options,
    add_output_options,
    keys_epilog,
    run_command,
)
from mfg.solve_run import PROG, SolveOptions, solve_mfg
from mfg.solver_config import SOLVE_MODES, SolverConfig
from mfg.system.scenario import Scenario

MODES = (*SOLVE_MODES, "both")

DESCRIPTION = """\
Solve the mean-field game of docs/model.md §4 (UAV swarm minimising the sensors' Age of
Information): the Nash equilibrium, the cooperative optimum (paper eq. 14) and the price of
anarchy. Scenario keys are set at the top level of the TOML file or with --set key=value;
solver keys in its [solver] table or with --set solver.key=value (e.g. --set solver.n=64).
Exit code 2 on bad input (nothing written). A run that reaches max_iter without meeting the
tolerance still writes its results, says so on stderr and records converged = false."""


def build_parser() -> Parser:
    p = Parser(prog=PROG, description=DESCRIPTION,
               epilog=keys_epilog(("Scenario", Scenario), ("Solver", SolverConfig, "solver")),
               formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_options(p)
    p.add_argument("--mode", choices=MODES, default="nash",
                   help="what to solve (default nash; both adds the price of anarchy)")
    add_output_options(p)
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """The ``solve-mfg`` entry point: bad input is one line on stderr and exit code 2."""
    return run_command(_run, PROG, argv)


def _run(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return solve_mfg(SolveOptions(args.out, args.config, tuple(args.overrides),
                                  mode=args.mode, overwrite=args.overwrite,
                                  figures=not args.no_figures,
                                  command=(PROG, *(argv if argv is not None else sys.argv[1:]))))


if __name__ == "__main__":
    raise SystemExit(main())
