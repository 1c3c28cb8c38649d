"""Grid convergence of the predicted Nash equilibrium: average AoI and density, n = 16 ... 256.

For each grid the Nash equilibrium of the benchmark scenario (40 slots, J = 100 sensors,
`normal` layout, docs/model.md defaults otherwise) is solved to relative exploitability 1e-3;
printed per grid: PDE steps, iterations, solve time, the average AoI, its change from the
previous grid and the observed order log2(change ratio); the density's change from the previous
grid, L1 over the slot-end densities averaged over the slots after restricting the finer grid
to the coarser one (2 x 2 block means, which is exact for cell averages), and its order; and
the Richardson extrapolation of the AoI from the three finest grids with the relative
distance of each grid's AoI from it.

    .venv/bin/python benchmarks/nash_grid_convergence.py [--grids 16 32 64 128 256]
                                                         [--transport implicit]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # see benchmarks/mfg_bench.py

import argparse
import math
import time

import numpy as np

from mfg.nash import make_problem, solve_nash
from mfg.runs.machine import with_load
from mfg.solver_config import TRANSPORTS, SolverConfig
from mfg.system.scenario import Scenario


def slot_end_densities(problem, m: np.ndarray) -> np.ndarray:
    """(slots, n, n): the density at each slot's end (every `substeps`-th PDE state)."""
    return m[problem.substeps::problem.substeps]


def restrict(m: np.ndarray) -> np.ndarray:
    """2 x 2 block means: cell averages of the grid with half as many cells per side."""
    s = m.shape
    return m.reshape(s[0], s[1] // 2, 2, s[2] // 2, 2).mean(axis=(2, 4))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", type=int, nargs="+", default=[16, 32, 64, 128, 256])
    ap.add_argument("--transport", default="implicit", choices=list(TRANSPORTS))
    args = ap.parse_args()
    sc = Scenario(num_sensors=100, episode_slots=40, layout="normal")
    print(f"transport {args.transport}; Nash to relative exploitability 1e-3")
    print(f"{'n':>4} {'steps':>5} {'iters':>5} {'Nash s':>7} {'AoI s':>9} {'dAoI':>9}"
          f" {'order':>5} {'dm L1':>9} {'order':>5}")
    aoi, dens, rows = {}, {}, []
    prev_n = None
    for n in sorted(args.grids):
        pr = make_problem(sc, SolverConfig(n=n, transport=args.transport))
        t0 = time.perf_counter()
        sol = solve_nash(pr)
        elapsed = time.perf_counter() - t0
        aoi[n] = sol.metrics["social_cost"]
        dens[n] = slot_end_densities(pr, sol.flow.m)
        d_aoi = d_m = order_aoi = order_m = math.nan
        if prev_n is not None:
            d_aoi = aoi[n] - aoi[prev_n]
            h2 = (sc.area / prev_n) ** 2
            d_m = float(np.mean(np.sum(np.abs(restrict(dens[n]) - dens[prev_n]), axis=(1, 2)))
                        * h2)
            if rows and not math.isnan(rows[-1][1]):
                order_aoi = math.log2(abs(rows[-1][1] / d_aoi))
                order_m = math.log2(rows[-1][2] / d_m)
            dens[prev_n] = None  # free the coarse grid's densities
        rows.append((n, d_aoi, d_m))
        print(with_load(f"{n:>4} {pr.steps:>5} {sol.iterations:>5} {elapsed:>7.2f}"
                        f" {aoi[n]:>9.5f} {d_aoi:>9.2e} {order_aoi:>5.2f} {d_m:>9.2e}"
                        f" {order_m:>5.2f}"), flush=True)
        prev_n = n
    ns = sorted(aoi)
    if len(ns) >= 3:
        a1, a2, a3 = (aoi[k] for k in ns[-3:])
        ratio = (a2 - a1) / (a3 - a2)
        p = math.log2(abs(ratio))
        limit = a3 + (a3 - a2) / (2**p - 1)
        print(f"Richardson from n = {ns[-3]}, {ns[-2]}, {ns[-1]}: order {p:.2f},"
              f" AoI -> {limit:.5f}")
        for k in ns:
            print(f"  n = {k:>3}: {100 * (aoi[k] - limit) / limit:+.3f}% from the extrapolation")


if __name__ == "__main__":
    main()
