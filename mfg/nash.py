"""Mean-field equilibria by iterating best responses on the discrete system (docs/model.md §4).

The discrete game is exact: a UAV is a Markov chain on the cells with transition matrix
B^{-1} T(v^k) (explicit transport), M(v^k)^{-1} (implicit) or E T(v^k; G^k) (muscl, with the
flux factors G^k frozen from the population's flow) per step (the FPK step of :mod:`mfg.fpk`),
the population acts on it only through its flow, and the HJB of :mod:`mfg.hjb` is the exact
Bellman equation of one UAV. (Implicit: column i of M depends on
v_i only, so the Bellman maximum of M(v)^T u - dt l(v) is taken cell by cell, and the cost of
step k is charged on the post-step density, ``Problem.acting``.)
The population state is the flow of (m, rho = m q(|v|), E = m |v|^2) over the steps: every
cost and every coupling is linear in it, so (donor-cell transports) a mixture of policies is a
convex combination of flows, which keeps m >= 0 and the mass exactly one. With muscl the step
depends on the population, so a mixture is played as the mass-weighted mean velocity and its
flow recomputed (:func:`mix_populations`).

- Nash: a UAV at x pays (eps/2)|v|^2 - q(|v|) g(x) / (J slot); best response by the HJB.
- Cooperative (paper eq. 14, in :mod:`mfg.cooperative`): the same machinery with the marginal
  social cost dS/drho from the adjoint of the age dynamics in place of the individual gain.

Iterations (MFGLib style: ``init_state`` / ``step``): fictitious play (weight 1/(k+1) on the
new best-response flow), a damped fixed point (constant weight), and an adaptive one (weight
1, halved whenever the exploitability grows: the fast finish). Logged every iteration:
exploitability (Nash: what one UAV gains by deviating, sum m0 (u^pop - u*) h^2 >= 0;
cooperative: the Frank-Wolfe gap of eq. 14), the FPK residual (L1 distance of the population
flow from the flow its best response generates), the HJB residual (relative change of u*), the
mass error and the wall time. Stop when exploitability <= atol + rtol * the first one, or when
it is round-off (below ``ROUNDOFF`` x the cost scale: the start is already an equilibrium), or
(not converged) when it stalls (:data:`STALL_WINDOW`): its best, falling at the rate
of the last window of iterations, would not reach the tolerance by ``max_iter``. Where the
coupling jumps with the population (the matching program's prices are piecewise constant in
it), a step of 1/64 towards the best response can move the gains by 3-5% and the iteration
crawls at a few 1e-3 of its first exploitability (docs/mfg.md).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from mfg.aging import AgeModel
from mfg.fpk import make_fpk
from mfg.grid import Grid
from mfg.hjb import HJB, make_hjb
from mfg.iteration_methods import ITERATION_METHODS, IterationMethod
from mfg.matching import MatchingAgeModel
from mfg.polling_models import polling_model
from mfg.population import Flow, initial_density, mix_populations, policy_flow
from mfg.runs.config import UserInputError
from mfg.sensor_classes import auto_assignment_n, auto_grid_n
from mfg.solver_config import SolverConfig
from mfg.system.layouts import scenario_sensors
from mfg.system.scenario import Scenario
from mfg.transport import Transport, transport_scheme


@dataclass
class Problem:
    """Everything compiled once for one scenario and solver config."""

    scenario: Scenario
    config: SolverConfig
    grid: Grid
    dt: float  # PDE time step, slot / substeps
    substeps: int
    steps: int  # K = episode_slots * substeps
    m0: np.ndarray
    a0: np.ndarray
    ages: AgeModel | MatchingAgeModel
    hjb: HJB
    fpk: Callable[..., np.ndarray]

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.steps + 1) * self.dt

    @property
    def transport(self) -> Transport:
        return transport_scheme(self.config.transport)

    def acting(self, m: np.ndarray) -> np.ndarray:
        """The densities that step k's velocity and costs act on, (K, n, n): the post-step
        m^{k+1} for implicit transport (as in the simulator: move, then poll), the pre-step
        m^k for explicit."""
        return m[1:] if self.transport.acts_after_step else m[:-1]


def time_step(scenario: Scenario, cfg: SolverConfig, h: float) -> tuple[float, int]:
    """dt = slot / substeps: the configured substeps, or automatically one per slot
    (implicit transport) or the fewest with dt sqrt(2) v_max <= courant h (explicit; muscl
    with ``muscl_courant``)."""
    scheme = transport_scheme(cfg.transport)
    if cfg.substeps == 0 and not scheme.courant_bounded:
        substeps = 1
    elif cfg.substeps == 0:
        courant = getattr(cfg, scheme.courant_setting)
        substeps = max(1, math.ceil(scenario.slot * math.sqrt(2) * scenario.v_max
                                    / (courant * h)))
    else:
        substeps = cfg.substeps
        bound = math.ceil(scenario.slot * math.sqrt(2) * scenario.v_max / h * (1 - 1e-12))
        if scheme.courant_bounded and substeps < bound:
            raise UserInputError(
                f"solver.substeps = {substeps} is too few for {cfg.transport} transport on this"
                f" grid: allowed >= {bound} (dt sqrt(2) v_max <= h), or solver.transport ="
                " 'implicit', or 0 (automatic)")
    return scenario.slot / substeps, substeps


MAX_ENTRIES = 30_000_000  # per stored array (240 MB): cells x steps, cells x sensors
# the class form stores each cell's links to the classes in range only (12 bytes each): up
# to 1.8 GB of them (a 31.6 km region at the automatic grid: 61 million)
MAX_LINK_ENTRIES = 150_000_000


def check_size(grid: Grid, steps: int, sensors: int, sparse: bool = False) -> None:
    """Refuse problems whose arrays would not fit in memory, before allocating any
    (``sparse``: ``sensors`` counts the class form's links per cell, stored sparse)."""
    limit = MAX_LINK_ENTRIES if sparse else MAX_ENTRIES
    for what, count, fix, most in (
            (f"cells x PDE steps = {grid.size} x {steps}", grid.size * steps,
             "reduce solver.n, episode_slots or solver.substeps (explicit transport: raise"
             " solver.courant)", MAX_ENTRIES),
            (f"cells x sensors = {grid.size} x {sensors}", grid.size * sensors,
             "reduce solver.n or num_sensors (the class form: solver.class_n)", limit)):
        if count > most:
            raise UserInputError(f"problem too large: {what} = {count:.3g} exceeds"
                                 f" {most:.0e} entries per array; {fix}")


def resolve_grid(scenario: Scenario, cfg: SolverConfig) -> SolverConfig:
    """``cfg`` with its grid sizes: ``solver.n`` and ``solver.assignment_n``, or the automatic
    ones where they are 0 (:func:`mfg.sensor_classes.auto_grid_n`: 32, finer where the field
    outgrows the radio range; :func:`mfg.sensor_classes.auto_assignment_n`: 8 blocks, more
    where a block would outgrow it)."""
    if not cfg.n:
        cfg = dataclasses.replace(cfg, n=auto_grid_n(scenario))
    if not cfg.assignment_n:
        cfg = dataclasses.replace(cfg, assignment_n=auto_assignment_n(scenario, cfg.n))
    return cfg


def check_problem_size(scenario: Scenario, cfg: SolverConfig) -> tuple[Grid, float, int]:
    """The grid, time step and substeps of a solve, refused (one line) when its arrays would
    be too large: what :func:`make_problem` checks first, callable before anything else."""
    cfg = resolve_grid(scenario, cfg)
    grid = Grid(cfg.n, scenario.area)
    dt, substeps = time_step(scenario, cfg, grid.h)
    columns = polling_model(cfg.polling).columns(scenario, cfg, grid.n)
    check_size(grid, scenario.episode_slots * substeps, columns,
               sparse=columns < scenario.num_sensors)
    return grid, dt, substeps


def make_problem(scenario: Scenario, cfg: SolverConfig, sensors: np.ndarray | None = None
                 ) -> Problem:
    cfg = resolve_grid(scenario, cfg)
    grid, dt, substeps = check_problem_size(scenario, cfg)
    sensors = scenario_sensors(scenario) if sensors is None else np.asarray(sensors, float)
    ages, a0 = make_ages(scenario, cfg, grid, sensors, substeps)
    return Problem(scenario, cfg, grid, dt, substeps, scenario.episode_slots * substeps,
                   initial_density(scenario, grid), a0, ages,
                   make_hjb(grid, sigma=scenario.sigma, dt=dt, v_max=scenario.v_max,
                            jit=cfg.jit, transport=cfg.transport),
                   make_fpk(grid, scenario.sigma, dt, cfg.transport, v_max=scenario.v_max))


def make_ages(scenario: Scenario, cfg: SolverConfig, grid: Grid, sensors: np.ndarray,
              substeps: int) -> tuple[AgeModel | MatchingAgeModel, np.ndarray]:
    """The age model of polling model ``cfg.polling`` and its initial ages
    (:class:`mfg.polling_models.PollingModel`)."""
    return polling_model(cfg.polling).make_ages(scenario, cfg, grid, sensors, substeps)


@dataclass
class Coupling:
    """What the population does to one UAV's cost: l = (c/2)|v|^2 + f, per step."""

    a: np.ndarray  # ages (K+1, J)
    c: np.ndarray  # (K, n, n)
    f: np.ndarray  # (K, n, n)


def nash_coupling(problem: Problem, flow: Flow) -> Coupling:
    """Individual cost of docs/model.md §4: c = eps + 2 beta g/(J slot v_max^2), f = -g/(J slot),
    g the gain of a UAV's poll: the proportional rule's, or the matching program's dual
    potential (§4b)."""
    sc, n = problem.scenario, problem.grid.n
    K = problem.steps
    a, g = problem.ages.ages_and_gains(flow.rho.reshape(K, -1), problem.a0, problem.dt)
    g = g.reshape(K, n, n)
    share = g / (problem.ages.num_sensors * sc.slot)
    c = problem.config.motion_cost + 2.0 * sc.channel.speed_penalty * share / sc.v_max**2
    return Coupling(a, c, -share)


def flow_cost(problem: Problem, coupling: Coupling, flow: Flow) -> float:
    """sum_k dt sum_i h^2 [c E/2 + f m]: the cost of one UAV drawn from the flow."""
    h2 = problem.grid.h**2
    return float(problem.dt * h2 * np.sum(0.5 * coupling.c * flow.energy
                                          + coupling.f * problem.acting(flow.m)))


def social_metrics(problem: Problem, flow: Flow, a: np.ndarray | None = None) -> dict:
    """Time-averaged AoI (the social cost), peak AoI, and the eq. 14 objective per second."""
    K = problem.steps
    if a is None:
        a = problem.ages.forward(flow.rho.reshape(K, -1), problem.a0, problem.dt)
    T = problem.scenario.horizon
    motion = (problem.dt * problem.scenario.num_uavs * problem.grid.h**2
              * 0.5 * problem.config.motion_cost * float(np.sum(flow.energy)))
    aoi_integral = problem.ages.aoi_integral(a)
    return {"social_cost": aoi_integral / T,
            "peak_aoi": float(problem.ages.sensor_ages(a).max()),
            "motion_cost": motion / T, "objective": (aoi_integral + motion) / T}


@dataclass
class Evaluation:
    coupling: Coupling
    u: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    best_response: Flow
    exploitability: float
    value: float  # the best response's cost, sum m0 u*(0) h^2


ROUNDOFF = 1e-10  # exploitabilities below this x the cost scale are round-off, not a gap
# A run stalls (stops, NOT converged) when, after at least this many iterations, its best
# exploitability falling at its geometric rate over the last this many would not reach the
# tolerance by solver.max_iter (measured: the matching model with 50 UAVs on 20 sensors crawls
# at 0.003 of its first exploitability, its gains jumping by 3-5% for a step of 1/64). At 50
# no run that converges within 50 iterations can change (the default solve takes 19).
STALL_WINDOW = 50


def evaluate(problem: Problem, flow: Flow, coupling_fn) -> Evaluation:
    """One outer iteration's work: coupling of the flow, best response (HJB), its flow (FPK)."""
    coupling = coupling_fn(problem, flow)
    u, vx, vy = problem.hjb.solve(coupling.c, coupling.f,
                                  population=flow.population(problem.acting))
    br = policy_flow(problem, vx, vy)
    value = float(np.sum(problem.m0 * u[0]) * problem.grid.h**2)
    return Evaluation(coupling, u, vx, vy, br, flow_cost(problem, coupling, flow) - value, value)


@dataclass
class IterState:
    k: int
    flow: Flow
    last: Evaluation | None = None
    first_exploitability: float | None = None
    roundoff: float = 0.0  # exploitability indistinguishable from zero (ROUNDOFF x cost scale)
    theta: float = 1.0  # current weight of the adaptive iteration
    kept: tuple[Flow, Evaluation] | None = None  # a backtracking iteration's last kept point
    keep: bool = True
    history: list[dict] = field(default_factory=list)
    started: float = field(default_factory=time.perf_counter)

    @property
    def kept_exploitability(self) -> float | None:
        """The exploitability of the last kept point (None before the first)."""
        return None if self.kept is None else self.kept[1].exploitability


class BestResponseIteration:
    """``init_state`` (the hovering population) and ``step`` (one outer iteration: evaluate,
    log, move the flow towards the best response by the method's weight); the method is
    ``solver.method``'s entry of :data:`mfg.iteration_methods.ITERATION_METHODS` unless
    given."""

    def __init__(self, problem: Problem, coupling_fn=nash_coupling,
                 method: IterationMethod | None = None):
        self.problem, self.coupling_fn = problem, coupling_fn
        self.method = ITERATION_METHODS[problem.config.method] if method is None else method

    @property
    def name(self) -> str:
        return self.method.name

    def weight(self, state: IterState) -> float:
        return self.method.weight(state, self.problem.config)

    def init_state(self, flow: Flow | None = None) -> IterState:
        """Start from ``flow`` (e.g. the Nash flow, for the cooperative problem) or from the
        hovering population."""
        if flow is None:
            n, K = self.problem.grid.n, self.problem.steps
            zero = np.zeros((K, n, n))
            flow = policy_flow(self.problem, zero, zero)
        return IterState(0, flow)

    def step(self, state: IterState) -> IterState:
        t0 = time.perf_counter()
        ev = evaluate(self.problem, state.flow, self.coupling_fn)
        if state.first_exploitability is None:
            state.first_exploitability = ev.exploitability
            state.roundoff = ROUNDOFF * max(abs(ev.value), abs(ev.value + ev.exploitability),
                                            1e-300)
        h2 = self.problem.grid.h**2
        fpk_res = float(np.max(np.sum(np.abs(ev.best_response.m - state.flow.m), axis=(1, 2))
                               * h2))
        hjb_res = (float(np.max(np.abs(ev.u - state.last.u)) / max(np.max(np.abs(ev.u)), 1e-300))
                   if state.last is not None else None)  # JSON null: no previous u yet
        masses = state.flow.m.sum(axis=(1, 2)) * h2
        state.history.append({
            "iteration": state.k,
            "exploitability": ev.exploitability,
            # relative to the first one; to the round-off level if the first one is below it
            "relative_exploitability": ev.exploitability / max(state.first_exploitability,
                                                               state.roundoff),
            "fpk_residual": fpk_res,
            "hjb_residual": hjb_res,
            "mass_error": float(np.max(np.abs(masses - 1.0))),
            "min_density": float(state.flow.m.min()),
            "iteration_time_s": time.perf_counter() - t0,
            "wall_time_s": time.perf_counter() - state.started,
        })
        weight = self.weight(state)
        if self.method.backtracks and not state.keep:  # back to the kept flow, a shorter step
            flow, ev = state.kept
        else:
            flow = state.flow
            if self.method.backtracks:
                state.kept = (flow, ev)
        state.flow = mix_populations(self.problem, flow, ev.best_response, weight)
        state.last = ev
        state.k += 1
        return state


@dataclass
class Solution:
    """A solved equilibrium: the best-response feedback policy, its flow, value and ages."""

    mode: str
    converged: bool
    iterations: int
    history: list[dict]
    vx: np.ndarray
    vy: np.ndarray
    u: np.ndarray
    flow: Flow
    aoi: np.ndarray
    exploitability: float  # of the returned pure policy, computed afresh
    metrics: dict
    message: str
    stalled: bool = False  # stopped early, not converged (STALL_WINDOW)


def iterations_to_tolerance(best_then: float, best_now: float, window: int,
                            target: float) -> float:
    """The iterations the best exploitability needs to fall from ``best_now`` to ``target`` if
    it keeps the geometric rate at which it fell from ``best_then`` over the last ``window``
    iterations (infinite where it did not fall): an optimistic projection where the rate
    slows, as it does when the iteration stalls."""
    if best_now <= target:
        return 0.0
    if best_now >= best_then:
        return math.inf
    return window * math.log(target / best_now) / math.log(best_now / best_then)


def run_iteration(problem: Problem, mode: str, coupling_fn, on_iteration=None,
                  start: Flow | None = None) -> Solution:
    """Iterate to the tolerance; then evaluate the returned pure policy once more."""
    cfg = problem.config
    it = BestResponseIteration(problem, coupling_fn)
    state = it.init_state(start)
    converged = False
    stall = None  # (projected iterations, best, its iteration, best of the window before)
    best, best_at, best_then = math.inf, 0, math.inf  # best_then: before the last window
    window = STALL_WINDOW if cfg.atol + cfg.rtol > 0.0 else 0  # no tolerance: run max_iter
    while state.k < cfg.max_iter:
        state = it.step(state)
        rec = state.history[-1]
        if on_iteration is not None:
            on_iteration(rec)
        if (rec["exploitability"] <= cfg.atol + cfg.rtol * state.first_exploitability
                or rec["exploitability"] <= state.roundoff):
            converged = True
            break
        if rec["exploitability"] < best:
            best, best_at = rec["exploitability"], rec["iteration"]
        if window and len(state.history) > window and state.k < cfg.max_iter:
            best_then = min(best_then, state.history[-window - 1]["exploitability"])
            target = max(cfg.atol + cfg.rtol * state.first_exploitability, state.roundoff)
            need = iterations_to_tolerance(best_then, best, window, target)
            if state.k + need > cfg.max_iter:  # cannot reach the tolerance at this rate
                stall = (need, best, best_at, best_then)
                break
    ev = state.last
    flow = ev.best_response
    final = evaluate(problem, flow, coupling_fn)
    a = final.coupling.a  # the flow's ages (both couplings run the age model forward on it)
    last = state.history[-1]
    if converged and state.first_exploitability <= state.roundoff:
        msg = (f"{mode}: converged in {state.k} iterations: the starting population is already"
               f" an equilibrium to round-off (exploitability {last['exploitability']:.3g},"
               f" round-off level {state.roundoff:.3g})")
    elif converged and last["exploitability"] > cfg.atol + cfg.rtol * state.first_exploitability:
        msg = (f"{mode}: converged in {state.k} iterations to round-off: exploitability"
               f" {last['exploitability']:.3g} is at the round-off level {state.roundoff:.3g}"
               f" ({last['relative_exploitability']:.2g} of the first, where rtol ="
               f" {cfg.rtol:g} cannot be told from round-off)")
    elif converged:
        msg = (f"{mode}: converged in {state.k} iterations (exploitability "
               f"{last['exploitability']:.3g}, {last['relative_exploitability']:.2g} of the first)")
    elif stall is not None:
        need, best, best_at, best_then = stall
        scale = max(state.first_exploitability, state.roundoff)
        fell = (f"fell {1.0 - best / best_then:.0%}" if best < best_then
                else "did not fall")
        more = f"~{need:.0f} more" if math.isfinite(need) else "never at that rate"
        msg = (f"{mode}: NOT converged, stalled after {state.k} iterations: the best"
               f" exploitability, {best:.3g} ({best / scale:.2g} of the first, iteration"
               f" {best_at}), {fell} in the last {window}, too slowly for rtol = {cfg.rtol:g}"
               f" by max_iter = {cfg.max_iter} ({more}); the last is"
               f" {last['exploitability']:.3g} ({last['relative_exploitability']:.2g})")
    else:
        msg = (f"{mode}: NOT converged after {state.k} iterations: exploitability "
               f"{last['exploitability']:.3g} is {last['relative_exploitability']:.2g} of the"
               f" first, above rtol = {cfg.rtol:g}")
    return Solution(mode, converged, state.k, state.history, ev.vx, ev.vy, ev.u, flow,
                    problem.ages.sensor_ages(a), final.exploitability,
                    social_metrics(problem, flow, a), msg, stalled=stall is not None)


def solve_nash(problem: Problem, on_iteration=None) -> Solution:
    """The Nash equilibrium of docs/model.md §4 by the configured iteration."""
    return run_iteration(problem, "nash", nash_coupling, on_iteration)
