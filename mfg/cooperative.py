"""Cooperative optimum (paper eq. 14): minimise over (m, v)

    S = int_0^T [ (1/J) sum_j a_j + I int (eps/2) |v|^2 m dx ] dt

subject to the FPK and the age dynamics, on the same discretisation as the Nash solver.

Two independent computations:

- the **optimality system**, which scales to any grid: S depends on the population only
  through its flow (rho = m q(|v|), E = m |v|^2), so its first variation is a per-UAV cost
  l = (c/2)|v|^2 + f with f = G / (h^2 dt), c = I eps - 2 beta f / v_max^2, where
  G = dS/drho is the discrete adjoint of the age dynamics (:meth:`AgeModel.adjoint`). The same
  HJB/FPK machinery then runs Frank-Wolfe (= fictitious play on this potential) or the damped
  iteration; the logged "exploitability" is the Frank-Wolfe gap, >= 0, zero at a stationary
  point.
- the **full NLP** in CasADi/IPOPT on coarse grids: states m^k, a^k and split velocities
  vx = vx^+ - vx^- (so the donor-cell fluxes are smooth, bilinear), the FPK (explicit or
  implicit transport, as configured) and age steps as equality constraints. Built once per
  problem shape with (m0, a0, the link matrices) as parameters, warm started from the
  optimality system; IPOPT's status is checked on every solve. Its feasible
  set contains every policy of the optimality system, so its optimum is never above it.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np
import scipy.sparse as sp

from mfg.aging import age_step, sample_ages
from mfg.grid import Grid
from mfg.nash import Coupling, Flow, Problem, Solution, run_iteration, social_metrics
from mfg.runs.config import UserInputError
from mfg.transport import NLP_TRANSPORTS


class CooperativeSolveError(RuntimeError):
    """IPOPT did not solve the cooperative NLP (its return status is in the message)."""


def cooperative_coupling(problem: Problem, flow: Flow) -> Coupling:
    """The marginal social cost of one UAV (first variation of eq. 14) as (c, f)."""
    sc, g = problem.scenario, problem.grid
    K = problem.steps
    rho = flow.rho.reshape(K, -1)
    a = problem.ages.forward(rho, problem.a0, problem.dt)
    f = (problem.ages.adjoint(rho, a, problem.dt) / (g.h**2 * problem.dt)).reshape(K, g.n, g.n)
    c = sc.num_uavs * problem.config.motion_cost - 2.0 * sc.channel.speed_penalty * f / sc.v_max**2
    return Coupling(a, c, f)


def solve_cooperative_optimality(problem: Problem, on_iteration=None,
                                 start: Flow | None = None) -> Solution:
    """The cooperative optimum by its optimality system (scales to the default grid).

    ``start``: the flow to start from (default hovering); starting from the Nash flow makes
    the optimum found the one reached by improving on the equilibrium."""
    return run_iteration(problem, "cooperative", cooperative_coupling, on_iteration, start)


def _donor_cell(n: int) -> list[tuple[int, int, int]]:
    """(cell, neighbour, direction) for every interior face crossing: dir 0..3 = E, W, N, S."""
    out = []
    for ix in range(n):
        for iy in range(n):
            i = ix * n + iy
            if ix < n - 1:
                out.append((i, i + n, 0))
            if ix > 0:
                out.append((i, i - n, 1))
            if iy < n - 1:
                out.append((i, i + 1, 2))
            if iy > 0:
                out.append((i, i - 1, 3))
    return out


@functools.cache
def _build_nlp(n: int, K: int, J: int, h: float, dt: float, nu: float, v_max: float,
               beta: float, rate: float, motion: float, tau: float, implicit: bool,
               sampling_rates: tuple[float, ...]):
    """The eq. 14 NLP for one problem shape; numbers that vary are parameters. Built once
    per shape (``_build_nlp.cache_info()`` counts the builds)."""
    N = n * n
    m0, a0 = ca.SX.sym("m0", N), ca.SX.sym("a0", J)
    Q, R = ca.SX.sym("Q", N, J), ca.SX.sym("R", N, J)  # p^(1/tau) and p Q (see AgeModel)
    B = sp.identity(N) - dt * nu * Grid(n, n * h).laplacian
    Bm = ca.DM(B.toarray())
    faces = _donor_cell(n)

    def transport(v, y):
        """T(v) y: what stays in each cell plus what arrives through each interior face (a
        face on the wall carries nothing: its outflow coefficient is put back)."""
        gains = [0] * N
        for i, j, d in faces:
            gains[j] = gains[j] + (dt / h) * v[i, d] * y[i]
        return (y - (dt / h) * y * ca.sum2(v) + ca.vertcat(*gains)
                + (dt / h) * y * _wall_outflow(v, n))

    # The states are cell masses m h^2 (sum one), not densities (~1/L^2): the FPK rows are then
    # of order one like the others, which IPOPT needs to converge on the implicit scheme.
    xs, lbx, ubx, g, cost = [], [], [], [], 0
    m, a = m0 * (h * h), a0
    V, M, A = [], [], []
    sample = sample_ages(K, dt, np.array(sampling_rates))  # newest samples' ages, (K+1, J)
    for k in range(K):
        v = ca.SX.sym("v", N, 4)  # vx^+, vx^-, vy^+, vy^-
        s2 = ca.sum2(v * v)
        m_next = ca.SX.sym("mass", N)
        a_next = ca.SX.sym("a", J)
        if implicit:  # M(v) m^{k+1} = m^k with M = B + I - T(v); costs on m^{k+1}
            fpk = ca.mtimes(Bm, m_next) + m_next - transport(v, m_next) - m
            acting = m_next
        else:  # B m^{k+1} = T(v) m^k; costs on m^k
            fpk = ca.mtimes(Bm, m_next) - transport(v, m)
            acting = m
        rho = acting * ((1 - beta * s2 / v_max**2) / (h * h))  # the polling density
        b = a if tau == 1.0 else a ** (1.0 / tau)
        den = ca.mtimes(Q, b)
        kappa = rate * b * ca.mtimes(R.T, rho / den)
        g += [fpk, a_next - age_step(a, kappa, dt, ca.exp, ca.DM(sample[k])), v_max**2 - s2]
        cost += dt * ca.sum1(a_next) / J + dt * motion * ca.sum1(acting * s2)
        xs += [ca.vec(v), m_next, a_next]
        lbx += [np.zeros(4 * N), np.zeros(N), np.full(J, 1e-9)]
        ubx += [np.full(4 * N, v_max), np.full(N, np.inf), np.full(J, np.inf)]
        V.append(v)
        M.append(m_next)
        A.append(a_next)
        m, a = m_next, a_next
    x = ca.vertcat(*xs)
    nlp = {"x": x, "p": ca.vertcat(m0, a0, ca.vec(Q), ca.vec(R)), "f": cost,
           "g": ca.vertcat(*g)}
    opts = {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-10,
                                           "warm_start_init_point": "yes",
                                           "warm_start_bound_push": 1e-9,
                                           "warm_start_mult_bound_push": 1e-9,
                                           "mu_init": 1e-3, "max_iter": 500}}
    solver = ca.nlpsol("coop", "ipopt", nlp, opts)
    ng = K * (N + J + N)
    lbg = np.concatenate([np.zeros(N + J), np.zeros(N)] * K)
    ubg = np.concatenate([np.zeros(N + J), np.full(N, np.inf)] * K)
    assert lbg.size == ng
    layout = ca.Function("layout", [x], [ca.horzcat(*[ca.vec(v) for v in V]),
                                         ca.horzcat(*M), ca.horzcat(*A)])
    return solver, np.concatenate(lbx), np.concatenate(ubx), lbg, ubg, layout


def _wall_outflow(v, n: int):
    """Sum of the velocity components that point into a wall, per cell (they move nothing)."""
    out = []
    for ix in range(n):
        for iy in range(n):
            i = ix * n + iy
            w = 0
            if ix == n - 1:
                w = w + v[i, 0]
            if ix == 0:
                w = w + v[i, 1]
            if iy == n - 1:
                w = w + v[i, 2]
            if iy == 0:
                w = w + v[i, 3]
            out.append(w)
    return ca.vertcat(*out)


def solve_cooperative_nlp(problem: Problem, start: Solution) -> tuple[dict, np.ndarray,
                                                                       np.ndarray]:
    """Solve the full NLP warm started from ``start`` (the optimality-system solution).

    Returns (metrics, m (K+1, n, n), ages (K+1, J))."""
    cfg, sc, g = problem.config, problem.scenario, problem.grid
    if g.n > cfg.nlp_max_n or sc.episode_slots > cfg.nlp_max_slots:
        raise UserInputError(
            f"the full cooperative NLP is for coarse problems: needs n <= nlp_max_n ="
            f" {cfg.nlp_max_n} and episode_slots <= nlp_max_slots = {cfg.nlp_max_slots}"
            f" (got n = {g.n}, episode_slots = {sc.episode_slots}); use cooperative ="
            " 'optimality'")
    if not problem.transport.nlp:
        allowed = " or ".join(repr(name) for name in NLP_TRANSPORTS)
        raise UserInputError(
            "the full cooperative NLP has the donor-cell transports only: solver.transport ="
            f" {cfg.transport!r} is out of range there, allowed {allowed}, or use"
            " cooperative = 'optimality'")
    if problem.substeps > 1:
        raise UserInputError(
            f"the full cooperative NLP takes one PDE step per slot: solver.substeps ="
            f" {problem.substeps} steps per slot is out of range, allowed 0 or 1 (implicit"
            " transport), or use cooperative = 'optimality'")
    K, N, J = problem.steps, g.size, problem.ages.num_sensors
    solver, lbx, ubx, lbg, ubg, layout = _build_nlp(
        g.n, K, J, g.h, problem.dt, 0.5 * sc.sigma**2, sc.v_max, sc.channel.speed_penalty,
        problem.ages.rate_constant, 0.5 * sc.num_uavs * cfg.motion_cost, problem.ages.tau,
        problem.transport.implicit,
        tuple(float(r) for r in np.broadcast_to(problem.ages.sampling_rate, (J,))))
    vx, vy = start.vx.reshape(K, N), start.vy.reshape(K, N)
    x0 = []
    for k in range(K):
        v = np.stack([np.maximum(vx[k], 0), np.maximum(-vx[k], 0), np.maximum(vy[k], 0),
                      np.maximum(-vy[k], 0)], axis=1)
        x0 += [v.reshape(-1, order="F"), start.flow.m[k + 1].ravel() * g.h**2,
               start.aoi[k + 1]]
    ages = problem.ages
    p = np.concatenate([problem.m0.ravel(), problem.a0, ages.Q.reshape(-1, order="F"),
                        ages.RT.T.reshape(-1, order="F")])
    res = solver(x0=np.concatenate(x0), p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    stats = solver.stats()
    if not stats["success"]:
        raise CooperativeSolveError(f"IPOPT failed on the cooperative NLP: "
                                    f"{stats['return_status']}")
    v, M, A = (np.asarray(z) for z in layout(res["x"]))
    m = np.concatenate([problem.m0.reshape(1, g.n, g.n), M.T.reshape(K, g.n, g.n) / g.h**2])
    a = np.concatenate([problem.a0[None], A.T])
    v = v.T.reshape(K, 4, N).transpose(0, 2, 1)  # (K, N, 4) in the order vx+, vx-, vy+, vy-
    s2 = np.sum(v * v, axis=2).reshape(K, g.n, g.n)
    beta = sc.channel.speed_penalty
    acting = problem.acting(m)
    flow = Flow(m, acting * (1 - beta * s2 / sc.v_max**2), acting * s2)
    metrics = social_metrics(problem, flow, a)
    metrics.update(iterations=int(stats["iter_count"]), return_status=stats["return_status"],
                   nlp_objective=float(res["f"]) / sc.horizon)
    return metrics, m, a
