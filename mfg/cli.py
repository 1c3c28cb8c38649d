"""``solve-mfg``: the mean-field equilibrium (Nash), the cooperative optimum, or both.

Writes DIR/solution.npz (x, y, t, m, vx, vy, u, aoi, sensors), DIR/summary.json, the resolved
config, seed and versions, and figures (density snapshots with sensors, velocity field, AoI
over time, convergence history). The folder appears only when the run finished.
"""

from __future__ import annotations

import os

# One BLAS thread: the sensor-coupling products are small matrix-vector products, which a
# multi-threaded OpenBLAS ran 7x slower on a shared 2-core machine. Set before numpy loads;
# an explicit OPENBLAS_NUM_THREADS in the environment wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mfg import hjb
from mfg.nash import Problem, Solution, make_problem, policy_flow, social_metrics, solve_nash
from mfg.runs.commandline import Parser, add_config_options, check_fits, keys_epilog, run_command
from mfg.runs.config import load_with_sections, to_mapping
from mfg.runs.results import check_out_dir, package_versions, results_dir, write_json
from mfg.solver_config import SolverConfig
from mfg.system.scenario import Scenario

PROG = "solve-mfg"
MODES = ("nash", "cooperative", "both")

DESCRIPTION = """\
Solve the mean-field game of docs/model.md §4 (UAV swarm minimising the sensors' Age of
Information): the Nash equilibrium, the cooperative optimum (paper eq. 14) and the price of
anarchy. Scenario keys are set at the top level of the TOML file or with --set key=value;
solver keys in its [solver] table or with --set solver.key=value (e.g. --set solver.n=64).
Exit code 2 on bad input (nothing written). A run that reaches max_iter without meeting the
tolerance still writes its results, says so on stderr and records converged = false."""


def build_parser() -> Parser:
    p = Parser(prog=PROG, description=DESCRIPTION,
               epilog=keys_epilog(("Scenario", Scenario), ("Solver (prefix solver.)",
                                                            SolverConfig)),
               formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_options(p)
    p.add_argument("--mode", choices=MODES, default="nash",
                   help="what to solve (default nash; both adds the price of anarchy)")
    p.add_argument("--out", required=True, metavar="DIR", help="results folder to create")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out folder")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    return p


def load_configs(path: str | None, overrides: Sequence[str]) -> tuple[Scenario, SolverConfig]:
    """Scenario from the TOML top level, SolverConfig from its [solver] table; --set keys
    starting with ``solver.`` go to the solver, the others to the scenario."""
    scenario, parts = load_with_sections(Scenario, {"solver": SolverConfig}, path, overrides)
    return scenario, parts["solver"]


class Progress:
    """tqdm counter of outer iterations, showing the exploitability and its ratio to the
    first one against the tolerance (not a fraction of max_iter: a solve usually stops at
    the tolerance after a few iterations)."""

    def __init__(self, label: str, rtol: float, file=None, disable: bool | None = None):
        from tqdm import tqdm
        self.rtol = rtol
        self.bar = tqdm(total=None, desc=label, unit="it", file=file or sys.stderr,
                        leave=True, disable=disable)

    def __call__(self, rec: dict) -> None:
        self.bar.update(1)
        self.bar.set_postfix_str(f"exploitability {rec['exploitability']:.3g},"
                                 f" {rec['relative_exploitability']:.2e} of the first"
                                 f" (stops at {self.rtol:g})")

    def close(self) -> None:
        self.bar.close()


SLOW_ITERATION_S = 10.0  # warn above this estimated time per outer iteration
# Measured on the 2-core development machine (default scenario, implicit transport): one outer
# iteration took 0.07 s at n = 32, 0.21 s at 64 and 0.92 s at 128, about (n/32)^2.15.
_ITERATION_S_AT_32 = 0.07


def solve_estimate(scenario: Scenario, solver: SolverConfig) -> tuple[float, float]:
    """(bytes, seconds per outer iteration) a solve will roughly need: the sensors' link
    matrices (J x n^2), and the density, value, policy and best-response fields of every PDE
    step (about 16 arrays of n^2 per step), in float64."""
    import math

    n2 = solver.n * solver.n
    per_slot = solver.substeps or 1
    if solver.transport == "explicit" and not solver.substeps:
        h = scenario.area / solver.n
        per_slot = math.ceil(scenario.slot * math.sqrt(2) * scenario.v_max
                             / (solver.courant * h))
    steps = scenario.episode_slots * per_slot
    need = 8 * n2 * (4 * scenario.num_sensors + 16 * (steps + 1))
    seconds = (_ITERATION_S_AT_32 * (solver.n / 32) ** 2.15 * steps / 40
               * max(1.0, scenario.num_sensors / 100))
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
        print(f"{PROG}: warning: solver.n = {solver.n} is slow: about {seconds:.0f} s per"
              f" outer iteration on a 2-core machine, up to {seconds * solver.max_iter / 3600:.1f}"
              f" h if it runs to solver.max_iter = {solver.max_iter} (usually a few"
              " iterations)", file=sys.stderr)


def solve_mode(problem: Problem, mode: str, start: Solution | None = None
               ) -> tuple[Solution, dict]:
    """One solve with a progress bar; returns the solution and its summary entry.
    The cooperative solve starts from ``start``'s flow (the Nash one) when given."""
    from mfg.cooperative import solve_cooperative_nlp, solve_cooperative_optimality
    bar = Progress(mode, problem.config.rtol)
    try:
        if mode == "nash":
            sol = solve_nash(problem, bar)
        else:
            sol = solve_cooperative_optimality(problem, bar,
                                               start.flow if start is not None else None)
    finally:
        bar.close()
    if not sol.converged:
        print(f"{PROG}: warning: {sol.message}", file=sys.stderr)
    hist = sol.history
    entry = {
        "converged": sol.converged,
        "message": sol.message,
        "iterations": sol.iterations,
        "exploitability_history": [r["exploitability"] for r in hist],
        "final_exploitability": sol.exploitability,
        "last_iterate_exploitability": hist[-1]["exploitability"],
        "relative_exploitability": hist[-1]["relative_exploitability"],
        "fpk_residual_history": [r["fpk_residual"] for r in hist],
        "hjb_residual_history": [r["hjb_residual"] for r in hist],
        "max_mass_error": max(r["mass_error"] for r in hist),
        "min_density": min(min(r["min_density"] for r in hist), float(sol.flow.m.min())),
        "solve_time_s": hist[-1]["wall_time_s"],
        "history": hist,  # every iteration: exploitability, residuals, mass, times
        **sol.metrics,
    }
    cfg = problem.config
    use_nlp = cfg.cooperative == "nlp" or (
        cfg.cooperative == "auto" and cfg.n <= cfg.nlp_max_n
        and problem.scenario.episode_slots <= cfg.nlp_max_slots and problem.substeps == 1)
    if mode == "cooperative" and use_nlp:
        t0 = time.perf_counter()
        metrics, _, _ = solve_cooperative_nlp(problem, sol)
        entry["nlp"] = {**metrics, "time_s": time.perf_counter() - t0}
    return sol, entry


def save_solution(path: Path, problem: Problem, sol: Solution) -> None:
    g = problem.grid
    np.savez_compressed(path, x=g.centres_1d, y=g.centres_1d, t=problem.times, m=sol.flow.m,
                        vx=sol.vx, vy=sol.vy, u=sol.u, aoi=sol.aoi,
                        sensors=problem.ages.sensors)


def density_scale(m: np.ndarray, ks: np.ndarray) -> float:
    """One colour-scale top for the density snapshots ``m[ks]`` (their largest value)."""
    return float(m[ks].max())


def speed_scale(vx: np.ndarray, vy: np.ndarray, ks: np.ndarray) -> float:
    """The colour-scale top of the velocity figure: the fastest speed in the frames shown
    (a tiny positive floor for a swarm at rest)."""
    return max(float(np.hypot(vx[ks], vy[ks]).max()), 1e-9)


def write_figures(out: Path, problem: Problem, sols: dict[str, Solution], hover: dict,
                  hover_aoi: np.ndarray) -> None:
    """The figures a person looks at first (matplotlib, Agg backend)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g, sensors, L = problem.grid, problem.ages.sensors, problem.scenario.area
    ext = (0.0, L, 0.0, L)
    for mode, sol in sols.items():
        ks = np.linspace(0, problem.steps, 4).round().astype(int)
        fig, axes = plt.subplots(1, 4, figsize=(16, 4.2), constrained_layout=True)
        dmax = density_scale(sol.flow.m, ks) * L * L  # one scale: the snapshots compare by eye
        for ax, k in zip(axes, ks, strict=True):
            im = ax.imshow(sol.flow.m[k].T * L * L, origin="lower", extent=ext, cmap="viridis",
                           vmin=0, vmax=dmax)
            ax.scatter(sensors[:, 0], sensors[:, 1], s=8, c="w", edgecolors="k", lw=0.3)
            ax.set_title(f"{mode}: density x L^2, t = {problem.times[k]:.0f} s")
            fig.colorbar(im, ax=ax, shrink=0.8)
        fig.savefig(out / f"density_{mode}.png", dpi=110)
        plt.close(fig)

        fig, axes = plt.subplots(1, 3, figsize=(15, 4.6), constrained_layout=True)
        X, Y = g.centres
        stride = max(1, g.n // 16)
        kv = np.linspace(0, problem.steps - 1, 3).round().astype(int)
        vtop = speed_scale(sol.vx, sol.vy, kv)  # the data's fastest speed, not v_max
        for ax, k in zip(axes, kv, strict=True):
            speed = np.hypot(sol.vx[k], sol.vy[k])
            im = ax.imshow(speed.T, origin="lower", extent=ext, cmap="magma", vmin=0,
                           vmax=vtop)
            sl = np.s_[::stride, ::stride]
            # an arrow at the fastest speed shown spans the distance between two arrows
            ax.quiver(X[sl], Y[sl], sol.vx[k][sl], sol.vy[k][sl], color="c", angles="xy",
                      scale_units="xy", scale=vtop / (stride * g.h))
            ax.scatter(sensors[:, 0], sensors[:, 1], s=6, c="w", edgecolors="k", lw=0.3)
            ax.set_title(f"{mode}: optimal velocity (m/s), t = {problem.times[k]:.0f} s")
            fig.colorbar(im, ax=ax, shrink=0.8)
        fig.savefig(out / f"velocity_{mode}.png", dpi=110)
        plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    ax.plot(problem.times, hover_aoi.mean(axis=1), "k:",
            label=f"hovering (avg {hover['social_cost']:.3g} s)")
    for mode, sol in sols.items():
        ax.plot(problem.times, sol.aoi.mean(axis=1),
                label=f"{mode} mean (avg {sol.metrics['social_cost']:.3g} s)")
        ax.plot(problem.times, sol.aoi.max(axis=1), "--", lw=0.8, label=f"{mode} max")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("expected AoI (s)")
    ax.legend()
    fig.savefig(out / "aoi.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    for mode, sol in sols.items():
        it = [r["iteration"] for r in sol.history]
        ax.semilogy(it, [max(r["relative_exploitability"], 1e-300) for r in sol.history],
                    label=f"{mode}: exploitability / first")
        ax.semilogy(it, [r["fpk_residual"] for r in sol.history], "--",
                    label=f"{mode}: FPK residual (L1)")
        ax.semilogy(it[1:], [r["hjb_residual"] for r in sol.history[1:]], ":",
                    label=f"{mode}: HJB residual (rel.)")
    ax.axhline(problem.config.rtol, color="gray", lw=0.8)
    ax.set_xlabel("outer iteration")
    ax.legend()
    fig.savefig(out / "convergence.png", dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    """The ``solve-mfg`` entry point: bad input is one line on stderr and exit code 2."""
    return run_command(_run, PROG, argv)


def _run(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    check_out_dir(args.out, args.overwrite)  # before any work (results_dir checks it again)
    scenario, solver = load_configs(args.config, args.overrides)
    check_solve_size(scenario, solver)  # before anything is allocated
    t0 = time.perf_counter()
    problem = make_problem(scenario, solver)  # every input check happens before any output
    warn_if_slow(scenario, solver)
    config = {**to_mapping(scenario), "solver": to_mapping(solver)}
    with results_dir(args.out, overwrite=args.overwrite, config=config, seed=scenario.seed,
                     command=[PROG, *(argv if argv is not None else sys.argv[1:])]) as out:
        modes = ["nash", "cooperative"] if args.mode == "both" else [args.mode]
        sols, entries = {}, {}
        for mode in modes:
            sols[mode], entries[mode] = solve_mode(problem, mode, sols.get("nash"))
        zero = np.zeros((problem.steps, solver.n, solver.n))
        hover_flow = policy_flow(problem, zero, zero)
        hover_aoi = problem.ages.forward(hover_flow.rho.reshape(problem.steps, -1), problem.a0,
                                         problem.dt)
        hover = social_metrics(problem, hover_flow, hover_aoi)
        save_solution(out / "solution.npz", problem, sols[modes[0]])
        if len(modes) == 2:
            save_solution(out / "solution_cooperative.npz", problem, sols["cooperative"])
        summary = {
            "mode": args.mode,
            "grid": {"n": solver.n, "h_m": problem.grid.h, "dt_s": problem.dt,
                     "transport": solver.transport, "substeps_per_slot": problem.substeps,
                     "steps": problem.steps},
            "casadi_jit": hjb.JIT_USED,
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
        if not args.no_figures:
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


if __name__ == "__main__":
    raise SystemExit(main())
