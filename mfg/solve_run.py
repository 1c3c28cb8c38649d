"""What ``solve-mfg`` does, as a library call: :func:`solve_mfg` solves the mean-field game
in this process from typed :class:`SolveOptions` and writes its results folder
(``solution.npz``, ``summary.json``, the resolved config, seed and versions, the figures); the
command (:mod:`mfg.cli`) and a grid cell's worker (:mod:`compare.engine.cell_runs`) both call
it. Beside it, what every solve checks first: its memory and time estimate
(:func:`solve_estimate`, :func:`check_solve_size`), its progress bar and its configs."""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mfg.polling_models import cooperative_models, polling_model
from mfg.runs.commandline import check_fits
from mfg.runs.config import UserInputError, load_with_sections, to_mapping
from mfg.runs.results import check_out_dir, package_versions, results_dir, write_json
from mfg.solver_config import SolverConfig
from mfg.system.scenario import Scenario

if TYPE_CHECKING:  # the solver and the figures load when a solve runs, not for --help
    from mfg.nash import Problem, Solution

PROG = "solve-mfg"


def load_configs(path: str | None, overrides: Sequence[str],
                 settings: Mapping[str, Any] | None = None) -> tuple[Scenario, SolverConfig]:
    """Scenario from the TOML top level, SolverConfig from its [solver] table (its grid
    resolved where ``solver.n = 0``: :func:`mfg.nash.resolve_grid`); typed ``settings`` (by
    dotted key) over the file, --set over both; keys starting with ``solver.`` go to the
    solver, the others to the scenario."""
    from mfg.nash import resolve_grid

    scenario, parts = load_with_sections(Scenario, {"solver": SolverConfig}, path, overrides,
                                         settings=settings)
    return scenario, resolve_grid(scenario, parts["solver"])


class Progress:
    """tqdm counter of outer iterations, showing the exploitability and its ratio to the
    first one against the tolerance (not a fraction of max_iter: a solve usually stops at
    the tolerance after a few iterations)."""

    def __init__(self, label: str, rtol: float, file=None, enabled: bool = True):
        from mfg.runs.progress import progress

        self.rtol = rtol
        # a bar on a terminal, plain lines at intervals in a log
        self.bar = progress(None, label, unit="it", enabled=enabled, prog=PROG, file=file)

    def __call__(self, rec: dict) -> None:
        self.bar.update(1)
        self.bar.set_postfix_str(f"exploitability {rec['exploitability']:.3g},"
                                 f" {rec['relative_exploitability']:.2e} of the first"
                                 f" (stops at {self.rtol:g})")

    def close(self) -> None:
        self.bar.close()


# the ages of the last and of the current Nash evaluation (the 31.6 km region: 1.7 GB each)
AGE_STATE_COPIES = 2
SLOW_ITERATION_S = 10.0  # warn above this estimated time per outer iteration
# Measured on the 2-core development machine (default scenario, implicit transport): one outer
# iteration took 0.07 s at n = 32, 0.21 s at 64 and 0.92 s at 128, about (n/32)^2.15.
_ITERATION_S_AT_32 = 0.07
# The matching model's slot programs on the sensors themselves (not their classes) grow with
# the assignment blocks: on a 1,000 km field with 100 sensors one outer iteration took 14-19 s
# with 64 x 64 blocks and 195 s with 128 x 128 (the grid's own part 0.3 and 1.4 s), about
# (blocks / 4096)^1.85; at the default 8 x 8 blocks this part is under 0.01 s
_BLOCKS_S_AT_4096, _BLOCKS_EXPONENT = 15.0, 1.85
# A long horizon costs more per slot (the ages to track grow with it): at n = 16, 100 sensors
# an outer iteration took 1.3-2.3 s at 200 slots, 3.8-4.0 s at 400, 9.8-12.1 s at 800 and
# ~50 s at 2,000, where the grid's part says 0.8 s; about 9.7e-6 s x slots^2 more
_HORIZON_S_PER_SLOT2 = 9.7e-6


def solve_estimate(scenario: Scenario, solver: SolverConfig) -> tuple[float, float]:
    """(bytes, seconds per outer iteration) a solve will roughly need: the sensors' (or
    their classes') link matrices (J x n^2), the density, value, policy and best-response
    fields of every PDE step (about 16 arrays of n^2 per step), and the age model's state of
    every step :data:`AGE_STATE_COPIES` times, in float64."""

    from mfg.nash import time_step

    n2 = solver.n * solver.n
    _, per_slot = time_step(scenario, solver, scenario.area / solver.n)  # the solve's own rule
    steps = scenario.episode_slots * per_slot
    # the sensors, or their classes
    model = polling_model(solver.polling)
    columns = model.columns(scenario, solver, solver.n)
    state = (model.state_floats or model.columns)(scenario, solver, solver.n)
    need = 8 * n2 * (4 * columns + 16 * (steps + 1)) + 8 * AGE_STATE_COPIES * state * (steps + 1)
    seconds = (_ITERATION_S_AT_32 * (solver.n / 32) ** 2.15 * steps / 40
               * max(1.0, columns / 100))
    seconds += _HORIZON_S_PER_SLOT2 * scenario.episode_slots ** 2 * max(1.0, columns / 100)
    if model.blocks and columns >= scenario.num_sensors:  # the class form's sparse program
        blocks = min(solver.assignment_n, solver.n) ** 2  # is in the grid's measured part
        seconds += (_BLOCKS_S_AT_4096 * (blocks / 4096) ** _BLOCKS_EXPONENT * steps / 40
                    * max(1.0, columns / 100))
    return need, seconds


def check_solve_size(scenario: Scenario, solver: SolverConfig) -> None:
    """Refuse a solve that cannot fit in memory (exit 2; make_problem also caps each array)."""
    need, _ = solve_estimate(scenario, solver)
    check_fits(need, f"solver.n = {solver.n} with {scenario.num_sensors} sensors and"
               f" {scenario.episode_slots} slots")


def warn_if_slow(scenario: Scenario, solver: SolverConfig) -> None:
    """Say on stderr how long an outer iteration will take when it is long."""
    _, seconds = solve_estimate(scenario, solver)
    if seconds > SLOW_ITERATION_S:
        blocks = (f" with {solver.assignment_n} x {solver.assignment_n} assignment blocks"
                  if polling_model(solver.polling).blocks else "")
        print(f"{PROG}: warning: solver.n = {solver.n}{blocks} is slow: about {seconds:.0f} s"
              f" per outer iteration on a 2-core machine, up to"
              f" {seconds * solver.max_iter / 3600:.1f} h if it runs to solver.max_iter ="
              f" {solver.max_iter} (usually a few iterations); a smaller solver.n or"
              " solver.assignment_n runs faster on a coarser model", file=sys.stderr)


def solve_mode(problem: Problem, mode: str, start: Solution | None = None
               ) -> tuple[Solution, dict]:
    """One solve with a progress bar; returns the solution and its summary entry (with the
    NLP check of a cooperative solve where :func:`mfg.modes.uses_nlp_check` says so)."""
    from mfg.modes import nlp_check, solve, summary_entry, uses_nlp_check

    bar = Progress(mode, problem.config.rtol)
    try:
        sol = solve(problem, mode, bar, start)
    finally:
        bar.close()
    if not sol.converged:
        print(f"{PROG}: warning: {sol.message}", file=sys.stderr)
    entry = summary_entry(sol)
    if mode == "cooperative" and uses_nlp_check(problem):
        entry["nlp"] = nlp_check(problem, sol)
    return sol, entry


def say_compiling(scenario: Scenario, solver: SolverConfig) -> None:
    """Say that the solver compiles before it does (seconds to tens of seconds with nothing
    else on the screen): CasADi's Hamiltonian as C once per process (make_problem), numba's
    kernels on the first iteration (cached on disk after the first run)."""
    from mfg.hamiltonian import grid_kernel
    from mfg.nash import check_problem_size
    from mfg.runs.progress import say

    check_problem_size(scenario, solver)  # a refused size says so alone, before this line
    if solver.jit and grid_kernel.cache_info().currsize == 0:
        say(PROG, "compiling the solver's kernels (CasADi's C code; numba's on the first"
                  " iteration, cached on disk after the first run)")



@dataclass(frozen=True)
class SolveOptions:
    """The options of a ``solve-mfg`` run: its settings (``--config``, typed ``settings`` by
    dotted key, ``--set`` pairs over them), what to solve (``mode``: nash, cooperative or
    both), the results folder, whether to draw the figures, and the command line its folder
    records (``command.json``)."""

    out: str | Path  # as given: "" is refused as empty, not taken for "."
    config: str | None = None
    overrides: tuple[str, ...] = ()
    settings: tuple[tuple[str, Any], ...] = ()
    mode: str = "nash"
    overwrite: bool = False
    figures: bool = True
    command: tuple[str, ...] = (PROG,)


def solve_mfg(args: SolveOptions) -> int:
    """Solve what ``args.mode`` names and write the results folder (the module doc of
    :mod:`mfg.cli`): every input checked before any output, the folder in place only once
    complete."""
    from mfg.modes import hovering_baseline, saved_solution, sensor_model_entry
    from mfg.nash import make_problem
    from mfg.plots import write_figures
    from mfg.solution_file import COOPERATIVE_SOLUTION_FILE, SOLUTION_FILE, save_solution

    check_out_dir(args.out, args.overwrite)  # before any work (results_dir checks it again)
    scenario, solver = load_configs(args.config, args.overrides, dict(args.settings))
    check_solve_size(scenario, solver)  # before anything is allocated
    if args.mode != "nash" and not polling_model(solver.polling).cooperative:
        allowed = " or ".join(repr(name) for name in cooperative_models())
        raise UserInputError(f"--mode {args.mode} needs solver.polling = {allowed}: the"
                             " cooperative optimum differentiates the age dynamics, which"
                             f" solver.polling = {solver.polling!r} does not allow"
                             " (docs/mfg.md); use --mode nash")
    t0 = time.perf_counter()
    say_compiling(scenario, solver)
    problem = make_problem(scenario, solver)  # every input check happens before any output
    warn_if_slow(scenario, solver)
    config = {**to_mapping(scenario), "solver": to_mapping(solver)}
    with results_dir(args.out, overwrite=args.overwrite, config=config, seed=scenario.seed,
                     command=list(args.command)) as out:
        modes = ["nash", "cooperative"] if args.mode == "both" else [args.mode]
        sols, entries = {}, {}
        for mode in modes:
            sols[mode], entries[mode] = solve_mode(problem, mode, sols.get("nash"))
        hover, hover_aoi = hovering_baseline(problem)
        save_solution(out / SOLUTION_FILE, saved_solution(problem, sols[modes[0]]), config)
        if len(modes) == 2:
            save_solution(out / COOPERATIVE_SOLUTION_FILE,
                          saved_solution(problem, sols["cooperative"]), config)
        summary = {
            "mode": args.mode,
            "grid": {"n": problem.grid.n, "h_m": problem.grid.h, "dt_s": problem.dt,
                     "transport": solver.transport, "substeps_per_slot": problem.substeps,
                     "steps": problem.steps},
            "sensor_model": sensor_model_entry(problem),
            "casadi_jit": problem.hjb.compiled,
            **({"iterations": entries[modes[0]]["iterations"]}),
            "results": entries,
            "social_cost": {m: e["social_cost"] for m, e in entries.items()},
            "hovering": hover,
        }
        if len(modes) == 2:
            summary["price_of_anarchy"] = (entries["nash"]["objective"]
                                           / entries["cooperative"]["objective"])
            summary["price_of_anarchy_aoi"] = (entries["nash"]["social_cost"]
                                               / entries["cooperative"]["social_cost"])
            if summary["price_of_anarchy"] < 1.0:  # a local optimum worse than Nash: say so
                print(f"{PROG}: warning: the cooperative solution's objective is above the"
                      " Nash one (a local optimum); price of anarchy"
                      f" {summary['price_of_anarchy']:.6g} < 1", file=sys.stderr)
        if args.figures:
            write_figures(out, problem, sols, hover, hover_aoi)
        summary["wall_time_s"] = time.perf_counter() - t0
        summary["versions"] = package_versions()
        write_json(out / "summary.json", summary)
    for mode in modes:
        e = entries[mode]
        print(f"{e['message']}; average AoI {e['social_cost']:.4g} s"
              f" (hovering {hover['social_cost']:.4g} s)")
    if "price_of_anarchy" in summary:
        print(f"price of anarchy {summary['price_of_anarchy']:.6g}")
    print(f"results in {args.out}")
    return 0
