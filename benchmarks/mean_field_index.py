"""The mean field's gain against the index (issue 33, item 4), printed with the load
(docs/reports/bound_record.md, "The mean field's gain against the index").

    .venv/bin/python benchmarks/mean_field_index.py --solutions DIR [--episodes 40]
    .venv/bin/python benchmarks/mean_field_index.py --solutions DIR --set solver.max_iter=10

Two scenarios where links are unequal (benchmarks/weight_suite.py's): the 2500 m field at
I = 20 and a depot in a field corner (I = 20, depot (0.1 L, 0.1 L), std 50 m). For each, the
matching equilibrium (``solve-mfg``'s defaults, solver.polling = "matching"; solved into
DIR/<scenario> unless there) and:

1. **Prediction**: the PDE's average AoI. The solve reads no ``heuristics`` setting (its
   program weighs p (a - s), docs/model.md §4b), so the simulator's weight cannot move it:
   the script checks that SolverConfig has no weight field and prints the one prediction.
2. **Controller**: ``evaluate-mfg``'s controller (v* or the lookahead motion, polling by the
   finite swarm's assignment) with ``heuristics.matching_weight`` = linear and maxweight, on
   the same episodes (seed 0): mean ± 95% CI and the paired difference, with the matching
   heuristic (hovering) beside.
3. **Order**: at every slot start, the slot's program at the PDE's own density (supply I m h²
   per cell, q = 1) and expected ages a_j(t), one poll per sensor: solved with the PDE's
   linear weight p a and with Max-Weight's p h (h + 2) (h = a / dt); the share of the
   polling mass both put on the same sensors, and Spearman's rank correlation between the
   PDE's per-sensor dual prices psi_j (the marginal value of polling j, linear weight; over
   the sensors whose capacity binds, psi_j > 0) and the Max-Weight index max_x p h (h + 2)
   over the supplied cells, and between the two weights' own indices. (The solver's program
   holds each sensor's age histogram, not its mean: this is the order at the mean ages.)
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from compare.stats import mean_ci95
from mfg.assignment_program import exact_assignment
from mfg.runs.config import from_mapping
from mfg.runs.machine import load_text, with_load
from mfg.solution_file import load_solution
from mfg.solver_config import SolverConfig
from mfg.system.channel import make_link_probability
from mfg.system.scenario import Scenario
from rl.evaluate import evaluate
from rl.heuristics import HeuristicConfig
from rl.methods import make_heuristic
from rl.mfg_policy import MFGPolicy, with_value

CORNER = {"uav_start": "depot", "depot_x": 0.1, "depot_y": 0.1, "depot_std": 50.0}
SCENARIOS = {"field2500": {"num_uavs": 20, "area": 2500.0}, "corner": {"num_uavs": 20, **CORNER}}
WEIGHTS = ("linear", "maxweight")
MOTIONS = ("feedback", "lookahead")


def solution(name: str, folder: Path, solver: dict) -> tuple[Scenario, object, float]:
    """(scenario, solution with its value, seconds solving) of one scenario's equilibrium."""
    from rl.auto_guide import solve_teacher

    sc = from_mapping(Scenario, SCENARIOS[name])
    secs = 0.0
    if not (folder / "solution.npz").exists():
        t0 = time.perf_counter()
        if solver:  # solve_teacher takes max_iter only; the rest are the solver's defaults
            solve_teacher(sc, folder, max_iter=int(solver["max_iter"]))
        else:
            solve_teacher(sc, folder, max_iter=None)
        secs = time.perf_counter() - t0
    return sc, with_value(folder, load_solution(folder)), secs


def controller_rows(sc: Scenario, sol, episodes: int) -> None:
    res = {}
    for motion in MOTIONS:
        for weight in WEIGHTS:
            t0 = time.perf_counter()
            pol = MFGPolicy(sol, polling="matching", motion=motion, weight=weight)
            res[motion, weight] = evaluate(pol, sc, episodes, 0)
            r = res[motion, weight]
            print(f"  controller {motion:9s} {weight:9s} {r.mean:7.3f} ± {r.ci95:.3f} s"
                  f"  ({time.perf_counter() - t0:.0f} s)")
        d, h = mean_ci95(res[motion, "maxweight"].avg_aoi - res[motion, "linear"].avg_aoi)
        base = res[motion, "linear"].mean
        print(f"  controller {motion:9s} maxweight - linear {d:+.3f} ± {h:.3f} s"
              f" ({100 * d / base:+.2f}% ± {100 * h / base:.2f}%)")
    for weight in WEIGHTS:
        r = evaluate(make_heuristic("matching", HeuristicConfig(matching_weight=weight)), sc,
                     episodes, 0)
        print(f"  matching heuristic (hovering) {weight:9s} {r.mean:7.3f} ± {r.ci95:.3f} s")


def order_rows(sc: Scenario, sol) -> None:
    """Item 3 of the module docstring, averaged over the slot starts."""
    n = len(sol.x)
    cell = sol.length / n
    xx, yy = np.meshgrid(sol.x, sol.y, indexing="ij")
    centres = np.stack([xx.ravel(), yy.ravel()], axis=1)
    link = sc.poll_capacity * make_link_probability(sc)(
        np.linalg.norm(centres[:, None, :] - sol.sensors[None, :, :], axis=-1))  # (N, J)
    steps = (len(sol.t) - 1) // sc.episode_slots
    share, rho_psi, rho_index = [], [], []
    for k in range(sc.episode_slots):
        supply = sc.num_uavs * sol.m[k * steps].ravel() * cell * cell
        used = supply > 1e-9 * sc.num_uavs
        p, s = link[used], supply[used]
        a = sol.aoi[k * steps]
        h = a / sc.slot
        w_lin, w_mw = p * a[None, :], p * (h * (h + 2))[None, :]
        cap = np.ones(len(a))
        pi_lin, psi_lin = exact_assignment(w_lin, s, cap)
        pi_mw, _ = exact_assignment(w_mw, s, cap)
        r_lin, r_mw = pi_lin.sum(axis=0), pi_mw.sum(axis=0)
        share.append(np.minimum(r_lin, r_mw).sum() / max(r_lin.sum(), 1e-300))
        index_mw, index_lin = w_mw.max(axis=0), w_lin.max(axis=0)
        priced = psi_lin > 0  # the sensors whose capacity binds: the others' price is 0
        if priced.sum() >= 3 and np.ptp(index_mw[priced]) > 0:
            rho_psi.append(spearmanr(psi_lin[priced], index_mw[priced]).statistic)
        if np.ptp(index_mw) > 0:
            rho_index.append(spearmanr(index_lin, index_mw).statistic)
    print(f"  order: polling mass on the same sensors (linear vs maxweight program)"
          f" {np.mean(share):.3f} (min {np.min(share):.3f}); Spearman(psi_linear, Max-Weight"
          f" index) over the priced sensors {np.mean(rho_psi):.3f} ({len(rho_psi)} slots);"
          f" Spearman(linear index, Max-Weight index) {np.mean(rho_index):.3f}"
          f" ({len(rho_index)} slots)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--solutions", type=Path, required=True, help="folder of the equilibria")
    ap.add_argument("--episodes", type=int, default=40)
    ap.add_argument("--max-iter", type=int, default=None,
                    help="the equilibrium's iterations (default: the solver's own)")
    ap.add_argument("scenarios", nargs="*", default=list(SCENARIOS))
    args = ap.parse_args()
    bad = sorted(set(args.scenarios) - set(SCENARIOS))
    if bad or args.episodes < 2:
        ap.error(f"scenarios from {', '.join(SCENARIOS)}, --episodes >= 2")
    fields = {f.name for f in dataclasses.fields(SolverConfig)}
    print(f"seed 0, {args.episodes} episodes, {load_text()}; SolverConfig has a weight field:"
          f" {any('weight' in f for f in fields)}")
    solver = {} if args.max_iter is None else {"max_iter": args.max_iter}
    for name in args.scenarios:
        sc, sol, secs = solution(name, args.solutions / name, solver)
        pred = float(sol.aoi.mean(axis=1)[1:].mean())
        print(f"\n{name} {SCENARIOS[name]}: PDE prediction {pred:.3f} s (either weight)"
              + (f"; solved in {secs:.0f} s" if secs else ""))
        controller_rows(sc, sol, args.episodes)
        order_rows(sc, sol)
    print(with_load("done"))


if __name__ == "__main__":
    main()
