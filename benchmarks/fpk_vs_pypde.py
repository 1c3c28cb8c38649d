"""FPK transports against py-pde at equal accuracy (time to an L1 error), measured in one run.

Three cases on a square with zero-flux walls, dm/dt + div(m v) = nu Lap m, from a Gaussian m0;
the exact solution stays Gaussian and the error is the L1 distance sum |m - m_exact| h^2 at T:

  * ``ou``: v = -theta (x - mu) on [0, 1]^2 (theta = 1, sigma = 0.1, T = 0.5; tests/test_fpk.py),
    target L1 2e-2;
  * ``translating``: v = (4, 3) m/s, nu = 2 m^2/s, s0 = 40 m from (400, 400) m, T = 40 s on a
    1000 m box (issue 12), target L1 0.05;
  * ``uav``: v = (6, 4.5) m/s (|v| = 7.5, the UAVs' regime), nu = 0.5 m^2/s (cell Peclet ~ 117
    at n = 128), otherwise as ``translating``, target L1 0.05.

Solvers:
  * ``donor`` (ours): ``mfg.fpk.solve_fpk(transport="explicit")``, donor-cell advection +
    implicit diffusion, first order, at Courant number 1 (its largest step);
  * ``muscl`` (ours): ``solve_fpk(transport="muscl")``, second order (mfg/muscl.py), at
    Courant number 0.8 (``--muscl-courant``): its error at a given grid is flat from 0.4 to 0.8
    and rises above it, where the positivity bound G <= 1/c clips the corner-transport term
    (L1 at n = 108, Courant 0.5 / 0.8 / 0.9 / 1: 0.0248 / 0.0255 / 0.0344 / 0.126 on
    ``translating``, 0.0433 / 0.0443 / 0.057 / 0.222 on ``uav``), so 0.8 takes the fewest steps
    to an accuracy;
  * py-pde: ``pde.PDE`` with the same equation written out, Neumann walls, central differences
    (second order), its fixed-step Runge-Kutta stepper on the numba backend (``--scheme
    euler``: explicit Euler, unstable with central advection above dt = 2 nu / |v|^2) at 0.9 of
    the explicit limits min(h^2 / (4 nu), h / max(|vx| + |vy|)), compared with exact point
    values.

For each solver the grid is the smallest n of the ladder n = 16 2^(k/8) whose error is <= the
target (a walk from a guess fitted to the grids tried so far); wall time is the median of
``--repeats`` solves (one solve when it takes over 5 s; py-pde's: more, until 1 s of solves).
py-pde compiles with numba once per grid (20-140 s each on the shared 2-core machine); that
compile is excluded from its wall time and printed separately. Each row also gives the
smallest density value (py-pde's central differences go negative at high Peclet numbers;
ours cannot). Prints the table and the ratios ours / py-pde.

    .venv/bin/python benchmarks/fpk_vs_pypde.py [--cases ou translating uav] [--repeats 3]
                                                [--max-n 512]

``--max-n`` caps the donor cell's search (it needs n ~ 724 for 0.05 on ``translating``, 90 s
a solve); a capped row says so and gives its error at the cap.
"""

from __future__ import annotations

import argparse
import logging
import statistics
import time
import warnings
from dataclasses import dataclass

import numpy as np

from mfg.fpk import solve_fpk
from mfg.grid import Grid
from mfg.runs.machine import with_load

LADDER = [int(round(16 * 2 ** (k / 8))) for k in range(60)]  # 16, 17, 19, 20, 22, ... ~2900
PILOTS = (32, 64)  # first grids evaluated (ours)
PEER_PILOT = 64  # py-pde's first grid


@dataclass(frozen=True)
class Case:
    """One benchmark problem: drift v(x, y) = a + b (x - mu) (componentwise)."""

    name: str
    length: float
    nu: float
    x0: tuple[float, float]
    s0: float
    t_end: float
    target: float
    drift: tuple[float, float] = (0.0, 0.0)  # constant part a
    theta: float = 0.0  # OU rate: b = -theta
    mu: tuple[float, float] = (0.0, 0.0)

    def velocity(self, X, Y):
        return (self.drift[0] - self.theta * (X - self.mu[0]),
                self.drift[1] - self.theta * (Y - self.mu[1]))

    def exact_final(self):
        x0, mu, v = np.array(self.x0), np.array(self.mu), np.array(self.drift)
        if self.theta == 0.0:
            return gaussian(x0 + v * self.t_end, self.s0**2 + 2 * self.nu * self.t_end)
        e = np.exp(-self.theta * self.t_end)
        return gaussian(mu + (x0 - mu) * e,
                        self.s0**2 * e**2 + self.nu * (1 - e**2) / self.theta)


CASES = {
    "ou": Case("ou", 1.0, 0.005, (0.3, 0.35), 0.08, 0.5, 2e-2, theta=1.0, mu=(0.5, 0.5)),
    "translating": Case("translating", 1000.0, 2.0, (400.0, 400.0), 40.0, 40.0, 0.05,
                        drift=(4.0, 3.0)),
    "uav": Case("uav", 1000.0, 0.5, (400.0, 400.0), 40.0, 40.0, 0.05, drift=(6.0, 4.5)),
}
COURANT = {"donor": 1.0, "muscl": 0.8}  # the step each takes (muscl: --muscl-courant)
TRANSPORT = {"donor": "explicit", "muscl": "muscl"}


def gaussian(mean, var):
    def density(x, y):
        with np.errstate(under="ignore"):
            return np.exp(-((x - mean[0]) ** 2 + (y - mean[1]) ** 2) / (2 * var)) / (
                2 * np.pi * var)
    return density


# ---------------------------------------------------------------- ours


def ours_case(case: Case, scheme: str, n: int):
    """Inputs of one solve on an n x n grid, and the error function of its result."""
    g = Grid(n, case.length)
    vx1, vy1 = case.velocity(*g.centres)
    steps = int(np.ceil(case.t_end * np.max(np.abs(vx1) + np.abs(vy1))
                        / (COURANT[scheme] * g.h)))
    with np.errstate(under="ignore"):
        m0 = g.cell_average(gaussian(case.x0, case.s0**2))
        ref = g.cell_average(case.exact_final())
    m0 /= m0.sum() * g.h**2
    vx, vy = np.broadcast_to(vx1, (steps, n, n)), np.broadcast_to(vy1, (steps, n, n))

    def solve():
        return solve_fpk(m0, vx, vy, length=case.length, sigma=np.sqrt(2 * case.nu),
                         dt=case.t_end / steps, transport=TRANSPORT[scheme])[-1]

    return solve, (lambda m: float(np.abs(m - ref).sum() * g.h**2)), steps


def time_ours(case: Case, scheme: str, n: int, repeats: int) -> dict:
    solve, err, steps = ours_case(case, scheme, n)
    times, m = [], None
    while len(times) < repeats and sum(times) < 5.0:
        t = time.perf_counter()
        m = solve()
        times.append(time.perf_counter() - t)
    return {"n": n, "steps": steps, "error": err(m), "time": statistics.median(times),
            "compile": None, "min": float(m.min())}


# ---------------------------------------------------------------- py-pde


def pypde_case(case: Case, n: int, dt_fraction: float, scheme: str):
    import pde
    from pde.solvers import EulerSolver, RungeKuttaSolver

    L = case.length
    grid = pde.CartesianGrid([[0.0, L], [0.0, L]], [n, n])
    a, th, mu = case.drift, case.theta, case.mu
    # div(m v) = v . grad m + m div v, v = a - theta (x - mu): div v = -2 theta
    rhs = (f"{case.nu!r} * laplace(m) + {2 * th!r} * m"
           f" - ({a[0]!r} - {th!r} * (x - {mu[0]!r})) * d_dx(m)"
           f" - ({a[1]!r} - {th!r} * (y - {mu[1]!r})) * d_dy(m)")
    eq = pde.PDE({"m": rhs}, bc={"derivative": 0})
    X, Y = grid.cell_coords[..., 0], grid.cell_coords[..., 1]
    m0 = pde.ScalarField(grid, gaussian(case.x0, case.s0**2)(X, Y))
    h = L / n
    vx, vy = case.velocity(X, Y)
    vmax = float(np.max(np.abs(vx) + np.abs(vy)))
    dt_limit = min(h * h / (4 * case.nu), h / vmax)  # explicit diffusion and advection limits
    steps = int(np.ceil(case.t_end / (dt_fraction * dt_limit)))
    # explicit Euler with central advection is unstable for dt > 2 nu / |v|^2 (0.16 s on
    # `translating`, below its advective limit): the fixed-step Runge-Kutta stepper is stable
    solver = (EulerSolver(eq, backend="numba") if scheme == "euler"
              else RungeKuttaSolver(eq, backend="numba", adaptive=False))
    ref = case.exact_final()(X, Y)
    return solver, m0, case.t_end / steps, steps, (
        lambda m: float(np.abs(m - ref).sum() * h * h))


def pypde_stepper(case: Case, n: int, dt_fraction: float, scheme: str) -> dict:
    """Build and compile py-pde's stepper on an n x n grid; one solve gives its error."""
    solver, m0, dt, steps, err = pypde_case(case, n, dt_fraction, scheme)
    t = time.perf_counter()
    stepper = solver.make_stepper(m0, dt)
    stepper(m0.copy(), 0.0, dt)  # one step: numba compiles the stepping loop here
    compile_time = time.perf_counter() - t
    state = m0.copy()
    stepper(state, 0.0, case.t_end)
    return {"stepper": stepper, "m0": m0, "steps": steps, "error": err(state.data), "err": err,
            "compile": compile_time, "min": float(state.data.min())}


def time_pypde(case: Case, n: int, peer: dict, repeats: int, min_seconds: float = 1.0) -> dict:
    """Median of at least ``repeats`` solves, more until ``min_seconds`` (its solves are short)."""
    times, state = [], None
    while len(times) < repeats or sum(times) < min_seconds:
        state = peer["m0"].copy()
        t = time.perf_counter()
        peer["stepper"](state, 0.0, case.t_end)
        times.append(time.perf_counter() - t)
    return {"n": n, "steps": peer["steps"], "error": peer["err"](state.data),
            "time": statistics.median(times), "compile": peer["compile"],
            "min": float(state.data.min())}


# ---------------------------------------------------------------- search and report


def smallest_grid(error, target: float, guess: float, max_n: int) -> int | None:
    """Smallest n of LADDER (<= max_n) with error(n) <= target, walking from the rung at
    ``guess`` (errors fall with n here); None if even max_n misses the target."""
    top = int(np.searchsorted(LADDER, max_n, side="right")) - 1
    i = min(int(np.searchsorted(LADDER, guess)), top)
    if error(LADDER[i]) <= target:
        while i > 0 and error(LADDER[i - 1]) <= target:
            i -= 1
        return LADDER[i]
    while error(LADDER[i]) > target:
        i += 1
        if i > top:
            return None
    return LADDER[i]


def guess(errors: dict, target: float, order: float) -> float:
    """Grid predicted from the two finest grids evaluated so far (their observed order), or from
    the finest one and the nominal order."""
    ns = sorted(errors)
    if len(ns) >= 2 and errors[ns[-2]] > errors[ns[-1]]:
        order = np.log(errors[ns[-2]] / errors[ns[-1]]) / np.log(ns[-1] / ns[-2])
    return ns[-1] * (errors[ns[-1]] / target) ** (1.0 / order)


def run_case(case: Case, args) -> list[tuple[str, dict | None, dict]]:
    errors = {scheme: {} for scheme in COURANT}

    def ours_error(scheme):
        def error(n):
            if n not in errors[scheme]:
                solve, err, _ = ours_case(case, scheme, n)
                errors[scheme][n] = err(solve())
            return errors[scheme][n]
        return error

    peers: dict[int, dict] = {}

    def peer_error(n: int) -> float:
        if n not in peers:
            peers[n] = pypde_stepper(case, n, args.dt_fraction, args.scheme)
        return peers[n]["error"]

    found = {}
    for scheme, order, cap in (("muscl", 2.0, LADDER[-1]), ("donor", 1.0, args.max_n)):
        for n in PILOTS:
            ours_error(scheme)(n)
        found[scheme] = smallest_grid(ours_error(scheme), case.target,
                                      guess(errors[scheme], case.target, order), cap)
    peer_error(PEER_PILOT)  # one compile; first guess: order 1.75 (each compile is minutes)
    n_peer = smallest_grid(peer_error, case.target,
                           guess({n: c["error"] for n, c in peers.items()}, case.target, 1.75),
                           LADDER[-1])
    rows = []
    # back to back on the same machine state: ours, then the peer (compiled already)
    for scheme in ("donor", "muscl"):
        n = found[scheme]
        rows.append((scheme, None if n is None else time_ours(case, scheme, n, args.repeats),
                     {"cap": args.max_n, "error_at_cap": errors[scheme].get(
                         max(k for k in errors[scheme]))}))
    rows.append(("py-pde", time_pypde(case, n_peer, peers[n_peer], args.repeats), {}))
    print(f"  grids tried (n: L1): donor {fmt(errors['donor'])}")
    print(f"                       muscl {fmt(errors['muscl'])}")
    print(f"                      py-pde {fmt({n: c['error'] for n, c in peers.items()})}")
    return rows


def fmt(errors: dict) -> dict:
    return {n: f"{e:.2e}" for n, e in sorted(errors.items())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--repeats", type=int, default=3, help="timed solves per case (median)")
    ap.add_argument("--scheme", choices=["euler", "rk"], default="rk",
                    help="py-pde's explicit stepper (fixed-step Runge-Kutta by default)")
    ap.add_argument("--dt-fraction", type=float, default=0.9,
                    help="py-pde time step as a fraction of its explicit stability limit")
    ap.add_argument("--max-n", type=int, default=512, help="largest grid for the donor cell")
    ap.add_argument("--muscl-courant", type=float, default=COURANT["muscl"],
                    help="muscl's Courant number dt max(|vx| + |vy|) / h, in (0, 1]")
    args = ap.parse_args()
    if not 0.0 < args.muscl_courant <= 1.0:
        ap.error(f"--muscl-courant = {args.muscl_courant} is out of range: allowed (0, 1]")
    COURANT["muscl"] = args.muscl_courant
    logging.getLogger("pde").setLevel(logging.ERROR)
    warnings.filterwarnings("ignore", module="pde")
    summary = []
    for name in args.cases:
        case = CASES[name]
        print(f"case {name}: target L1 <= {case.target:g} at T = {case.t_end:g}")
        print(f"  {'solver':8s} {'n':>5s} {'steps':>6s} {'L1 error':>9s} {'wall s':>9s}"
              f" {'compile s':>9s} {'min m':>10s}", flush=True)
        rows = run_case(case, args)
        for scheme, r, extra in rows:
            if r is None:
                print(with_load(f"  {scheme:8s} not reached for n <= {extra['cap']} (L1"
                                f" {extra['error_at_cap']:.3g} at the largest grid tried)"))
                continue
            comp = "" if r["compile"] is None else f"{r['compile']:9.1f}"
            print(f"  {scheme:8s} {r['n']:5d} {r['steps']:6d} {r['error']:9.2e} {r['time']:9.4f}"
                  f" {comp:>9s} {r['min']:10.2e}", flush=True)
        summary.append((name, {s: r for s, r, _ in rows}))
    print()
    for name, r in summary:
        peer = r["py-pde"]
        for scheme in ("donor", "muscl"):
            if r[scheme] is None:
                print(with_load(f"{name}: {scheme} did not reach the target within --max-n"))
                continue
            ours = r[scheme]["time"]
            print(with_load(f"{name}: {scheme} / py-pde wall time = {ours / peer['time']:,.2f}"
                            f" (with py-pde's compile:"
                            f" {ours / (peer['time'] + peer['compile']):.3g})"))


if __name__ == "__main__":
    main()
