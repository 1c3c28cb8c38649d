"""Timings of the mean-field solver beside a floor measured in the same run.

For n = 32, 64, 128, 256 with 40 slots and J = 100 sensors (docs/model.md defaults otherwise,
`normal` layout): the floor (sparse factorisation of the implicit diffusion matrix plus one
solve per PDE step), one FPK solve, one outer iteration (coupling + HJB + FPK), and the whole
Nash solve to relative exploitability 1e-3 with its iteration count.

    .venv/bin/python benchmarks/mfg_bench.py [--grids 32 64 128 256]
                                             [--transports implicit muscl explicit] [--repeat 3]

Then the HJB step's Hamiltonian: CasADi's generated grid kernel (what the step evaluates)
against a hand-written compiled kernel of the same function (mfg/hamiltonian_reference.py),
both on the differences of a value function from a real HJB step at n = 128 and on random
inputs (whose quadrant choices defeat branch prediction), best of 20 interleaved runs each,
printed as ns per cell and the ratio CasADi / hand-written (target <= 2).
"""

from __future__ import annotations

import os

# One BLAS thread: the sensor-coupling products are small matrix-vector products, which a
# multi-threaded OpenBLAS ran 7x slower on a shared 2-core machine. Set before numpy loads;
# an explicit OPENBLAS_NUM_THREADS in the environment wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import functools
import math
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mfg import hamiltonian
from mfg.fpk import make_fpk
from mfg.hamiltonian_reference import reference_grid_hamiltonian
from mfg.nash import evaluate, make_problem, nash_coupling, policy_flow, solve_nash
from mfg.runs.machine import with_load
from mfg.solver_config import TRANSPORTS, SolverConfig
from mfg.system.scenario import Scenario


def best_of(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def floor_time(problem) -> float:
    """Factorise B = I - dt nu Lap and do one solve per step: what any implicit FPK pays."""
    g = problem.grid
    B = (sp.identity(g.size, format="csc")
         - problem.dt * 0.5 * problem.scenario.sigma**2 * g.laplacian).tocsc()
    b = np.full(g.size, 1.0)

    def run():
        lu = spla.splu(B, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                       options={"SymmetricMode": True})
        for _ in range(problem.steps):
            lu.solve(b)

    return run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", type=int, nargs="+", default=[32, 64, 128, 256])
    ap.add_argument("--transports", nargs="+", default=["implicit"], choices=list(TRANSPORTS))
    ap.add_argument("--kernel-only", action="store_true", help="only the Hamiltonian timing")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    sc = Scenario(num_sensors=100, episode_slots=40, layout="normal")
    if not args.kernel_only:
        solver_table(sc, args)
    hamiltonian_kernel_table(sc)


def solver_table(sc: Scenario, args) -> None:
    print(f"{'transport':>9} {'n':>4} {'steps':>5} {'floor s':>8} {'FPK s':>8} {'FPK/floor':>9} "
          f"{'iter s':>8} {'Nash s':>8} {'iters':>5} {'rel expl':>9} {'social':>7} "
          f"{'iter/(n2 log n)':>15}")
    for transport in args.transports:
        base = None
        for n in args.grids:
            pr = make_problem(sc, SolverConfig(n=n, rtol=1e-3, transport=transport))
            zero = np.zeros((pr.steps, n, n))
            t_floor = best_of(floor_time(pr), args.repeat)
            # the FPK as the solver calls it, set-up included (make_fpk compiles it)
            vx = np.full((pr.steps, n, n), 7.0)
            vy = np.full((pr.steps, n, n), -5.0)
            t_fpk = best_of(lambda pr=pr, vx=vx, vy=vy, transport=transport: make_fpk(
                pr.grid, sc.sigma, pr.dt, transport, v_max=sc.v_max)(pr.m0, vx, vy),
                args.repeat)
            flow = policy_flow(pr, zero, zero)
            t_iter = best_of(lambda pr=pr, flow=flow: evaluate(pr, flow, nash_coupling),
                             args.repeat)
            t0 = time.perf_counter()
            sol = solve_nash(pr)
            t_nash = time.perf_counter() - t0
            scale = t_iter / (n * n * math.log(n))
            base = base or scale
            print(f"{transport:>9} {n:>4} {pr.steps:>5} {t_floor:>8.4f} {t_fpk:>8.4f} "
                  f"{t_fpk / t_floor:>9.2f} {t_iter:>8.4f} {t_nash:>8.3f} {sol.iterations:>5} "
                  f"{sol.history[-1]['relative_exploitability']:>9.2e} "
                  f"{sol.metrics['social_cost']:>7.3f} {scale / base:>15.2f}")


def hamiltonian_kernel_table(sc: Scenario, n: int = 128, runs: int = 20) -> None:
    """CasADi's generated kernel vs the hand-written one, on real and on random inputs."""
    pr = make_problem(sc, SolverConfig(n=n, transport="implicit"))
    zero = np.zeros((pr.steps, n, n))
    coupling = nash_coupling(pr, policy_flow(pr, zero, zero))
    u, _, _ = pr.hjb.solve(coupling.c, coupling.f)
    k = pr.steps // 2
    p_real = np.zeros((n, n, 4))
    hamiltonian.one_sided_differences(u[k], pr.grid.h, p_real)
    rng = np.random.default_rng(1)
    inputs = {"real HJB step": (p_real.reshape(-1, 4), coupling.c[k].ravel(),
                                coupling.f[k].ravel()),
              "random": (rng.normal(0, 1, (n * n, 4)), rng.uniform(0.01, 1, n * n),
                         rng.normal(size=n * n))}
    kernel = hamiltonian.grid_kernel()
    if kernel is None:
        print("no C compiler: CasADi's kernel is not compiled, nothing to compare")
        return
    print(f"\nHamiltonian grid evaluation, n = {n} ({n * n} cells), best of {runs}:")
    print(f"{'inputs':>14} {'CasADi ns/cell':>14} {'hand ns/cell':>12} {'ratio':>6}"
          f" {'max |diff|':>10}")
    for name, (p, c, f) in inputs.items():
        p = np.ascontiguousarray(p)
        out, ref = np.zeros(n * n * 7), np.zeros((n * n, 7))
        t_casadi, t_hand = [], []
        flat = p.ravel()
        casadi_run = functools.partial(kernel, flat, c, f, sc.v_max, out)
        hand_run = functools.partial(reference_grid_hamiltonian, p, c, f, sc.v_max, ref)
        hand_run()  # compiled (numba) before timing
        for _ in range(runs):  # interleaved, so that both see the same machine state
            t_casadi.append(best_of(casadi_run, 1))
            t_hand.append(best_of(hand_run, 1))
        diff = float(np.max(np.abs(out.reshape(-1, 7) - ref)))
        a, b = min(t_casadi) / (n * n) * 1e9, min(t_hand) / (n * n) * 1e9
        print(with_load(f"{name:>14} {a:>14.1f} {b:>12.1f} {a / b:>6.2f} {diff:>10.1e}"))


if __name__ == "__main__":
    main()
