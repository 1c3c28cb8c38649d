"""FPK solver against py-pde at equal accuracy, measured in the same run.

The problem (the Ornstein-Uhlenbeck case of tests/test_fpk.py): on [0, 1]^2 with zero-flux walls,

    dm/dt + div(m v) = nu Lap m,   v = -theta (x - mu),   nu = sigma^2 / 2,

from a Gaussian m0 centred at X0 with standard deviation S0; the exact solution stays Gaussian
(mean mu + (X0 - mu) e^{-theta t}, variance S0^2 e^{-2 theta t} + sigma^2 (1 - e^{-2 theta t}) /
(2 theta)), and the error is the L1 distance sum |m - m_exact| h^2 at T_END.

Solvers:
  * ours: ``mfg.fpk.solve_fpk`` (donor-cell advection + implicit diffusion, first order), time
    step at Courant number 1 (its largest allowed step), compared with exact cell averages;
  * py-pde: ``pde.PDE`` with the same equation written out, nu Lap m + theta (2 m + (x - mu) . grad
    m), Neumann walls (the Gaussian is negligible there), central differences (second order),
    its explicit Euler (default) or fixed-step Runge-Kutta stepper on the numba backend, time
    step a fixed fraction of the explicit stability limit, compared with exact point values.

For each error target, each solver's grid is the smallest n of the ladder n = 16 2^(k/8) whose
error is <= the target: a walk from a guess (fitted to the grids tried so far) that stops when the
next smaller rung fails. Wall time is the median of ``--repeats`` solves (py-pde's: more, until
1 s of solves), ours then py-pde back to back. py-pde compiles with numba once per grid (even
its numpy backend compiles its operators); that compile time (building the stepper and its
first step) is excluded from its wall time and printed separately. Prints a table, the grids
tried and the ratio ours / py-pde.

    .venv/bin/python benchmarks/fpk_vs_pypde.py [--targets 2e-2 1e-2] [--repeats 3]

Run time is dominated by py-pde's compiles, 20-90 s each (three grids for the default target:
~2.5 min on the shared 2-core machine). Our first-order scheme needs n ~ 5.3 / target cells per
side (n = 558 for 1e-2, 20-60 s a solve), so the default target is looser than 1e-2;
``--targets 2e-2 1e-2`` took 15 min on the shared machine.
"""

from __future__ import annotations

import argparse
import logging
import statistics
import time
import warnings

import numpy as np

from mfg.fpk import solve_fpk
from mfg.grid import Grid

SIGMA, THETA, T_END = 0.1, 1.0, 0.5
X0, S0, MU = np.array([0.3, 0.35]), 0.08, np.array([0.5, 0.5])
NU = 0.5 * SIGMA**2
LADDER = [int(round(16 * 2 ** (k / 8))) for k in range(60)]  # 16, 17, 19, 20, 22, ... ~2900
PILOTS = (32, 64)  # first grids evaluated


def gaussian(mean, var):
    return lambda x, y: np.exp(-((x - mean[0]) ** 2 + (y - mean[1]) ** 2) / (2 * var)) / (
        2 * np.pi * var)


def exact_final():
    e = np.exp(-THETA * T_END)
    return gaussian(MU + (X0 - MU) * e, S0**2 * e**2 + SIGMA**2 * (1 - e**2) / (2 * THETA))


# ---------------------------------------------------------------- ours


def ours_case(n: int):
    """Inputs of one solve on an n x n grid, and the error function of its result."""
    g = Grid(n, 1.0)
    X, Y = g.centres
    vx1, vy1 = -THETA * (X - MU[0]), -THETA * (Y - MU[1])
    steps = int(np.ceil(T_END * np.max(np.abs(vx1) + np.abs(vy1)) / g.h))  # Courant number 1
    m0 = g.cell_average(gaussian(X0, S0**2))
    m0 /= m0.sum() * g.h**2
    vx, vy = np.broadcast_to(vx1, (steps, n, n)), np.broadcast_to(vy1, (steps, n, n))
    ref = g.cell_average(exact_final())

    def solve():
        return solve_fpk(m0, vx, vy, length=1.0, sigma=SIGMA, dt=T_END / steps)[-1]

    return solve, (lambda m: float(np.abs(m - ref).sum() * g.h**2)), steps


def ours_error(n: int) -> float:
    solve, err, _ = ours_case(n)
    return err(solve())


def time_ours(n: int, repeats: int) -> dict:
    solve, err, steps = ours_case(n)
    times, m = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        m = solve()
        times.append(time.perf_counter() - t)
    return {"n": n, "steps": steps, "error": err(m), "time": statistics.median(times),
            "compile": None}


# ---------------------------------------------------------------- py-pde


def pypde_case(n: int, scheme: str, dt_fraction: float):
    import pde
    from pde.solvers import EulerSolver, RungeKuttaSolver

    grid = pde.CartesianGrid([[0.0, 1.0], [0.0, 1.0]], [n, n])
    cx, cy = float(MU[0]), float(MU[1])
    rhs = (f"{NU!r} * laplace(m) + {THETA!r} * (2 * m + (x - {cx!r}) * d_dx(m)"
           f" + (y - {cy!r}) * d_dy(m))")
    eq = pde.PDE({"m": rhs}, bc={"derivative": 0})
    X, Y = grid.cell_coords[..., 0], grid.cell_coords[..., 1]
    m0 = pde.ScalarField(grid, gaussian(X0, S0**2)(X, Y))
    h = 1.0 / n
    vmax = THETA * float(np.max(np.abs(X - MU[0]) + np.abs(Y - MU[1])))
    dt_limit = min(h * h / (4 * NU), h / vmax)  # explicit diffusion and advection limits
    steps = int(np.ceil(T_END / (dt_fraction * dt_limit)))
    cls = EulerSolver if scheme == "euler" else RungeKuttaSolver
    solver = cls(eq, backend="numba")
    ref = exact_final()(X, Y)
    return solver, m0, T_END / steps, steps, (lambda m: float(np.abs(m - ref).sum() * h * h))


def pypde_stepper(n: int, scheme: str, dt_fraction: float) -> dict:
    """Build and compile py-pde's stepper on an n x n grid; one solve gives its error."""
    solver, m0, dt, steps, err = pypde_case(n, scheme, dt_fraction)
    t = time.perf_counter()
    stepper = solver.make_stepper(m0, dt)
    stepper(m0.copy(), 0.0, dt)  # one step: numba compiles the stepping loop here
    compile_time = time.perf_counter() - t
    state = m0.copy()
    stepper(state, 0.0, T_END)
    return {"stepper": stepper, "m0": m0, "steps": steps, "error": err(state.data), "err": err,
            "compile": compile_time}


def time_pypde(n: int, case: dict, repeats: int, min_seconds: float = 1.0) -> dict:
    """Median of at least ``repeats`` solves, more until ``min_seconds`` (its solves are short)."""
    times, state = [], None
    while len(times) < repeats or sum(times) < min_seconds:
        state = case["m0"].copy()
        t = time.perf_counter()
        case["stepper"](state, 0.0, T_END)
        times.append(time.perf_counter() - t)
    return {"n": n, "steps": case["steps"], "error": case["err"](state.data),
            "time": statistics.median(times), "compile": case["compile"]}


# ---------------------------------------------------------------- search and report


def smallest_grid(error, target: float, guess: float) -> int:
    """Smallest n of LADDER with error(n) <= target, walking from the rung at ``guess``
    (errors fall with n here, so the walk stops at the first change of sign)."""
    i = min(int(np.searchsorted(LADDER, guess)), len(LADDER) - 1)
    if error(LADDER[i]) <= target:
        while i > 0 and error(LADDER[i - 1]) <= target:
            i -= 1
        return LADDER[i]
    while error(LADDER[i]) > target:
        i += 1
        if i == len(LADDER):
            raise SystemExit(f"no grid up to n = {LADDER[-1]} reaches L1 error {target:g}")
    return LADDER[i]


def guess(errors: dict, target: float, order: float) -> float:
    """Grid predicted from the two finest grids evaluated so far (their observed order), or from
    the finest one and the nominal order."""
    ns = sorted(errors)
    if len(ns) >= 2 and errors[ns[-2]] > errors[ns[-1]]:
        order = np.log(errors[ns[-2]] / errors[ns[-1]]) / np.log(ns[-1] / ns[-2])
    return ns[-1] * (errors[ns[-1]] / target) ** (1.0 / order)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=float, nargs="+", default=[2e-2],
                    help="L1 error levels to compare at")
    ap.add_argument("--repeats", type=int, default=3, help="timed solves per case (median)")
    ap.add_argument("--scheme", choices=["euler", "rk"], default="euler",
                    help="py-pde's explicit stepper")
    ap.add_argument("--dt-fraction", type=float, default=0.9,
                    help="py-pde time step as a fraction of its explicit stability limit")
    args = ap.parse_args()
    logging.getLogger("pde").setLevel(logging.ERROR)
    warnings.filterwarnings("ignore", module="pde")

    print(f"OU drift theta = {THETA}, sigma = {SIGMA}, T = {T_END}, L1 error at T vs exact")
    head = f"{'target':>8s}  {'solver':24s} {'n':>5s} {'steps':>6s} {'L1 error':>9s}"
    print(head + f" {'wall s':>9s} {'compile s':>9s}")
    pypde_name = f"py-pde numba {args.scheme}"
    ours_err: dict[int, float] = {}
    peer_cases: dict[int, dict] = {}

    def ours_error_cached(n: int) -> float:
        if n not in ours_err:
            ours_err[n] = ours_error(n)
        return ours_err[n]

    def peer_error(n: int) -> float:
        if n not in peer_cases:
            peer_cases[n] = pypde_stepper(n, args.scheme, args.dt_fraction)
        return peer_cases[n]["error"]

    for n in PILOTS:  # ours is cheap there: two pilots give its observed order
        ours_error_cached(n)
    peer_error(PILOTS[0])  # one compile; first guess: order 1.75, observed here at n = 32-99
    rows = []
    for target in sorted(args.targets, reverse=True):
        n_ours = smallest_grid(ours_error_cached, target, guess(ours_err, target, 1.0))
        n_peer = smallest_grid(peer_error, target,
                               guess({n: c["error"] for n, c in peer_cases.items()}, target, 1.75))
        # Back to back on the same machine state: ours, then the peer (compiled already).
        ours = time_ours(n_ours, args.repeats)
        peer = time_pypde(n_peer, peer_cases[n_peer], args.repeats)
        for name, r in (("ours (solve_fpk)", ours), (pypde_name, peer)):
            comp = "" if r["compile"] is None else f"{r['compile']:9.1f}"
            print(f"{target:8.0e}  {name:24s} {r['n']:5d} {r['steps']:6d} {r['error']:9.2e}"
                  f" {r['time']:9.4f} {comp}", flush=True)
        rows.append((target, ours, peer))
    print("grids tried (n: L1 error): ours", {n: f"{e:.2e}" for n, e in sorted(ours_err.items())})
    print("                         py-pde",
          {n: f"{c['error']:.2e}" for n, c in sorted(peer_cases.items())})
    print()
    for target, ours, peer in rows:
        with_compile = ours["time"] / (peer["time"] + peer["compile"])
        print(f"L1 <= {target:.0e}: ours / py-pde wall time = {ours['time'] / peer['time']:,.1f}"
              f" (against py-pde's time with its compile time: {with_compile:.3g})")


if __name__ == "__main__":
    main()
