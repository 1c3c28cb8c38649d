"""The slot's transportation program of the matching model (docs/model.md §4b) and its duals:
max sum pi w s.t. row sums <= supply, column sums <= cap, solved exactly by the network simplex
(POT's ``ot.emd``, with column generation over the classes that can matter, and the least
optimal prices where the program is degenerate) or smoothed by entropy (log-domain Sinkhorn).
:mod:`mfg.matching` builds the program of each slot from the UAV mass and the sensors' age
classes and reads a UAV's gain from these prices.
"""

from __future__ import annotations

import math
import os
import sys

import numba
import numpy as np
from scipy.special import logsumexp

EMD_MAX_ITER = 10**8
REDUCED_WEIGHT_TOL = 1e-9  # s of age: a class whose reduced weight exceeds it enters the program


def transport_duals(w: np.ndarray, supply: np.ndarray, cap: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(pi (N, M), psi (M,)) of max sum pi w s.t. row sums <= supply, column sums <= cap,
    pi >= 0, exactly (network simplex; a dummy row and column take the unused capacity and the
    idle supply at zero weight). psi >= 0 are the column prices."""
    n_rows, n_cols = w.shape
    total_supply, total_cap = float(supply.sum()), float(cap.sum())
    a = np.append(supply, total_cap)
    b = np.append(cap, total_supply)
    # solved transposed (classes as the simplex's sources): the same program, several times
    # faster where the UAV mass sits in a few blocks (docs/performance.md, "(g)")
    cost_t = np.zeros((n_cols + 1, n_rows + 1))
    cost_t[:n_cols, :n_rows] = -w.T
    plan_t, log = pot().emd(b, a, cost_t, log=True, numItermax=EMD_MAX_ITER)
    if log.get("warning"):
        raise RuntimeError(f"assignment program not solved: {log['warning']}")
    v = log["u"]  # the transposed program's source potentials are the columns' (classes')
    # reduced costs c - u - v >= 0; the dummy column (idle supply) prices at zero weight
    psi = np.maximum(v[-1] - v[:-1], 0.0)
    return plan_t[:n_cols, :n_rows].T, psi


POT_BACKENDS = ("PYTORCH", "JAX", "CUPY", "TENSORFLOW")


def pot():
    """POT, imported on first use without its array backends: the network simplex runs on
    numpy arrays, and POT's import of torch was most of the first solve's time
    (docs/performance.md, "(g)"). Where torch is already loaded its backend costs nothing and
    is left on."""
    if "ot" not in sys.modules and "torch" not in sys.modules:
        keys = [f"POT_BACKEND_DISABLE_{b}" for b in POT_BACKENDS]
        saved = {k: os.environ.get(k) for k in keys}
        os.environ.update({k: "1" for k in keys})
        try:
            import ot
        finally:  # the switches are POT's import-time reads; leave the environment as it was
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
    import ot

    return ot


def exact_assignment(w: np.ndarray, supply: np.ndarray, cap: np.ndarray,
                     start: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(pi, psi) of the exact program by column generation: solve on the candidate classes
    (``start``, else those with the largest weights, enough to hold 1.5 x the supply), add
    every excluded class whose reduced weight max_x (w - phi) is positive, repeat."""
    n_cols = w.shape[1]
    if start is None:
        need = min(n_cols, int(math.ceil(1.5 * supply.sum() / max(cap.max(), 1e-300))) + 8)
        start = np.argsort(-w.max(axis=0), kind="stable")[:need]
    cand = np.unique(start)
    while True:
        pi_c, psi_c = transport_duals(w[:, cand], supply, cap[cand])
        phi = np.maximum((w[:, cand] - psi_c).max(axis=1), 0.0)
        out = np.setdiff1d(np.arange(n_cols), cand)
        if out.size == 0:
            break
        enter = out[(w[:, out] - phi[:, None]).max(axis=0) > REDUCED_WEIGHT_TOL]
        if enter.size == 0:
            break
        cand = np.concatenate([cand, enter])
    pi = np.zeros(w.shape)
    psi = np.zeros(n_cols)
    pi[:, cand] = pi_c
    psi[cand] = minimal_prices(w[:, cand], pi_c, supply, cap[cand])
    # an excluded class is unsaturated: its price is zero, and no cell gains from it (checked)
    return pi, psi


def minimal_prices(w: np.ndarray, pi: np.ndarray, supply: np.ndarray, cap: np.ndarray
                   ) -> np.ndarray:
    """The smallest optimal column prices psi of the program whose optimal plan is ``pi``.

    Why: the program is degenerate (equal supplies, capacities that add up), so its optimal
    duals form a face, and the network simplex returns one vertex of it that jumps under
    perturbations of the density of 1e-9 (psi moved by 0.73 s of 35 at n = 32, hovering): the
    gain of the game was an arbitrary pick, not a function of the population. The optimal
    prices form a lattice (Shapley & Shubik 1971); its least element gives every cell its
    largest potential phi_x, the value the assignment loses without the last unit of supply
    at x (the left derivative of the value in s_x): the mean-field limit of a UAV's
    difference reward V(swarm) - V(swarm without it).

    Computed as the least solution of the optimality conditions, difference constraints in
    (psi, y = -phi): psi_j >= 0, psi_j >= y_x + w_xj (dual feasibility); y_x >= psi_j - w_xj
    where pi_xj > 0 (complementary slackness), y_x >= 0 where row x is not used up; by
    Bellman-Ford rounds from the lower bounds (no positive cycle: a feasible dual exists)."""
    scale = max(float(supply.max(initial=0.0)), float(cap.max(initial=0.0)), 1e-300)
    basic = pi > 1e-12 * scale
    slack_row = pi.sum(axis=1) < supply - 1e-12 * scale
    # a zero-weight cycle of the plan's support creeps by round-off: settled within tol
    tol = 1e-11 * max(float(np.abs(w).max(initial=0.0)), 1.0)
    psi = _least_prices(np.ascontiguousarray(w, dtype=float), basic, slack_row, tol,
                        w.shape[0] + w.shape[1] + 1)
    if psi is None:
        raise RuntimeError("minimal prices: the optimality conditions did not settle (a"
                           " positive cycle: the plan is not optimal)")
    return psi


@numba.njit(cache=True)
def _least_prices(w, basic, slack_row, tol, rounds):
    """The Bellman-Ford rounds of :func:`minimal_prices` (None if they do not settle within
    ``rounds``): psi_j = max(0, max_x y_x + w_xj), y_x = max(0 if row x has slack, max over
    basic edges psi_j - w_xj), from psi = 0 and y = 0 on slack rows, -inf elsewhere. Compiled:
    in numpy the rounds were a fifth of an iteration (docs/performance.md, "(g)")."""
    n_rows, n_cols = w.shape
    y = np.full(n_rows, -np.inf)
    for x in range(n_rows):
        if slack_row[x]:
            y[x] = 0.0
    psi = np.zeros(n_cols)
    psi_new = np.zeros(n_cols)
    y_new = np.empty(n_rows)
    for _ in range(rounds):
        psi_new[:] = 0.0
        for x in range(n_rows):
            if y[x] == -np.inf:
                continue
            for j in range(n_cols):
                v = y[x] + w[x, j]
                if v > psi_new[j]:
                    psi_new[j] = v
        settled = True
        for j in range(n_cols):
            if psi_new[j] - psi[j] > tol:
                settled = False
        for x in range(n_rows):
            best = 0.0 if slack_row[x] else -np.inf
            for j in range(n_cols):
                if basic[x, j]:
                    v = psi_new[j] - w[x, j]
                    if v > best:
                        best = v
            if best != y[x] and best - y[x] > tol:  # -inf to finite: not settled
                settled = False
            y_new[x] = best
        if settled:
            return psi_new.copy()
        psi[:] = psi_new
        y[:] = y_new
    return None


def entropic_assignment(w: np.ndarray, supply: np.ndarray, cap: np.ndarray, tau: float,
                        psi0: np.ndarray | None = None, tol: float = 1e-9,
                        max_iter: int = 100_000) -> tuple[np.ndarray, np.ndarray]:
    """(pi, psi) of the entropic program max sum pi w - tau sum pi (log(pi / s_x) - 1), same
    constraints (every unit of supply polls, an idle column takes what the capacity cannot),
    by dual block-coordinate ascent (log-domain Sinkhorn with the capacity as an inequality)."""
    n_rows, n_cols = w.shape
    excess = max(float(supply.sum()) - float(cap.sum()), 0.0)
    idle = excess > 0.0  # an idle column only where the supply exceeds the capacity
    wi = np.hstack([w, np.zeros((n_rows, 1))]) if idle else w
    capi = np.append(cap, excess) if idle else cap
    psi = np.zeros(wi.shape[1]) if psi0 is None else np.append(psi0, 0.0)[:wi.shape[1]]
    log_supply = np.log(np.maximum(supply, 1e-300))[:, None]
    log_cap = np.log(np.maximum(capi, 1e-300))
    with np.errstate(under="ignore"):  # far classes weigh exp(-large): zero is right
        return _sinkhorn(wi, psi, log_supply, log_cap, tau, tol, max_iter, n_cols)


def _sinkhorn(wi, psi, log_supply, log_cap, tau, tol, max_iter, n_cols):
    """The iteration of :func:`entropic_assignment` (idle column, if any, last)."""
    for _ in range(max_iter):
        phi = tau * logsumexp((wi - psi) / tau, axis=1)
        col = logsumexp((wi - phi[:, None]) / tau + log_supply, axis=0)
        new = np.maximum(tau * (col - log_cap), 0.0)
        done = np.max(np.abs(new - psi)) <= tol
        psi = new
        if done:
            break
    else:
        raise RuntimeError(f"entropic assignment did not converge in {max_iter} iterations"
                           f" (temperature {tau:g})")
    phi = tau * logsumexp((wi - psi) / tau, axis=1)
    pi = np.exp((wi - phi[:, None] - psi) / tau + log_supply)
    return pi[:, :n_cols], psi[:n_cols]
