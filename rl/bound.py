"""A certified lower bound on every policy's expected average AoI (docs/model.md, "A lower
bound for every policy"): the Lagrangian relaxation of each UAV's one poll per slot.

For each episode (its initial ages A(0) and UAV start positions, replayed like
:mod:`rl.floor` replays the evaluation's random numbers), UAV i's success probability on
sensor j in slot t is at most p̄_ijt = c_poll p_link(max(0, d_ij(0) - reach_t)), reach_t =
v_max t dt + m_t (v_max = 0 for the hover bound), m_t a noise allowance; several UAVs on one
sensor succeed with probability 1 - prod(1 - p) <= min(1, sum_i p̄_ijt x_ijt). Pricing each
UAV's poll in slot t at lam_it >= 0 splits the problem into one DP per sensor
(:mod:`rl.bound_dp`); for any lam, sum_j V_j(lam) - sum lam is a lower bound. We optimise lam
(L-BFGS on a smoothed dual, then the exact dual) and report the exact dual at the best lam
found, never an estimate; ``bound = max(floor, dual)``, the floor of rl/floor.py being valid
too.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from mfg.system.channel import make_link_probability
from mfg.system.layouts import scenario_sensors
from mfg.system.scenario import Scenario
from rl import bound_dp
from rl.evaluate import EvalResult, evaluate
from rl.floor import Replay, floor_of

NOISE_MISS = 1e-6  # the probability allowed for any UAV to drift beyond its noise allowance
CANDIDATES = 8  # UAVs kept apart per sensor and slot (the rest merged, a relaxation)
ITERATIONS = 30  # L-BFGS steps per stage of the optimisation (every iterate is valid)
HOPELESS = 0.99  # stop after a smoothed stage when the mean dual is below this x the floor


def link_table(scenario: Scenario) -> tuple[np.ndarray, float]:
    """(table, step): upper bounds on c_poll p_link(d) q(s) over every distance at least the
    grid point k step and every speed s (q <= q(0) = 1), for k = 0, 1, ...; read at the grid
    point at or below a distance. p_link is decreasing in d when the LoS excess loss is at
    most the NLoS one (both factors of the SNR loss then grow with d: the defaults), so the
    table is p_link at its points; otherwise it holds the supremum over the points beyond each
    (not certified between them)."""
    sc = scenario
    diagonal = sc.area * math.sqrt(2.0)
    step = max(0.25, diagonal / 100_000)
    grid = np.arange(0.0, diagonal + 2.0 * step, step)
    table = sc.poll_capacity * make_link_probability(sc)(grid)
    if sc.channel.eta_los_db > sc.channel.eta_nlos_db:
        table = np.maximum.accumulate(table[::-1])[::-1]
    return table, step


def noise_allowance(scenario: Scenario) -> np.ndarray:
    """(T,) m_t: how far the position noise may carry a UAV by slot t, beyond its own flight,
    save with probability at most :data:`NOISE_MISS` over every UAV and slot (the noise
    summed with reflection-adapted signs is a Gaussian walk of per-axis std sigma sqrt(t dt),
    and P(|W_t| > m) = exp(-m^2 / (2 sigma^2 t dt)) in 2-D)."""
    sc = scenario
    t = np.arange(1, sc.episode_slots + 1) * sc.slot
    if sc.sigma == 0:
        return np.zeros_like(t)
    return sc.sigma * np.sqrt(t) * math.sqrt(2.0 * math.log(sc.num_uavs * sc.episode_slots
                                                            / NOISE_MISS))


def schedules(scenario: Scenario, start_pos: np.ndarray, sensors: np.ndarray, *,
              flying: bool, candidates: int = CANDIDATES) -> bound_dp.Schedule:
    """The link bounds of B episodes with UAV starts ``start_pos`` (B, I, 2): flying (reach
    v_max t dt + m_t) or hovering (reach m_t)."""
    sc = scenario
    t = np.arange(1, sc.episode_slots + 1) * sc.slot
    reach = (sc.v_max * t if flying else 0.0) + noise_allowance(sc)
    d0 = np.linalg.norm(start_pos[:, :, None, :] - sensors[None, None, :, :], axis=-1)
    table, step = link_table(sc)
    return bound_dp.schedule(d0, reach, table, step, candidates)


def marginal_ages(a0: np.ndarray, scenario: Scenario) -> np.ndarray:
    """(B, T) the age entering each slot of the I-th oldest sensor on the floor's path
    (oldest first, every poll a success): the age the last of the slot's polls removes."""
    sc = scenario
    a = np.array(a0, dtype=float)
    n = min(sc.num_uavs, a.shape[1])
    rows = np.arange(len(a))[:, None]
    out = np.empty((len(a), sc.episode_slots))
    for t in range(sc.episode_slots):
        a += sc.slot
        part = np.argpartition(a, a.shape[1] - n, axis=1)[:, a.shape[1] - n:]
        out[:, t] = a[rows, part].min(axis=1)
        a[rows, part] = sc.slot
    return out


def _initial(sched: bound_dp.Schedule, a0: np.ndarray, scenario: Scenario) -> np.ndarray:
    """(B, T, I) starting multipliers: half of UAV i's best link times the gain of the
    floor's marginal refresh in slot t, w (a_t - dt) min(slots left, J / I) (w = 1 / (J T)),
    which is within a factor of about two of the optimum from I = 1 to 30."""
    sc = scenario
    b, n_sensor, slots = sched.shape
    best = np.zeros((b, slots, sc.num_uavs))
    rows = np.arange(b)[:, None, None, None]
    tt = np.arange(slots)[None, None, :, None]
    np.maximum.at(best, (rows, tt, sched.cand), sched.clink)
    left = np.minimum(slots - np.arange(slots), n_sensor / sc.num_uavs)
    gain = (marginal_ages(a0, sc) - sc.slot) * left / (n_sensor * slots)
    return 0.5 * best * gain[:, :, None]


@dataclass
class Solved:
    """The duals of B episodes at the best multipliers found."""

    value: np.ndarray  # (B,) exact dual, s (a valid lower bound)
    lam: np.ndarray  # (B, T, I) the multipliers that gave it
    evaluations: int  # dual evaluations spent


def solve(sched: bound_dp.Schedule, a0: np.ndarray, scenario: Scenario, *,
          budget_s: float | None = None, stages: tuple[float, ...] = (0.05, 0.0),
          iterations: int = ITERATIONS, lam0: np.ndarray | None = None,
          age_cap: int | None = None) -> Solved:
    """Maximise the duals of B episodes over the multipliers: L-BFGS-B on the duals smoothed
    at ``stages`` x scale (last 0: exact), each stage at most ``iterations`` steps (and all
    within ``budget_s`` seconds if given: a time limit makes the result depend on the
    machine). After a smoothed stage it stops if no episode's dual reaches
    :data:`HOPELESS` x the floor on average (the floor then stands: ``bound = max(floor,
    dual)``).
    Every exact evaluation is a valid bound: the best one per episode is kept. ``age_cap``:
    :func:`rl.bound_dp.dual`'s (None: exact)."""
    dt, n_uav = scenario.slot, scenario.num_uavs
    b, _, slots = sched.shape
    floor = floor_of(a0, scenario).avg_aoi
    scale = floor * floor / (scenario.num_sensors * slots * dt)  # a typical refresh gain
    unit = np.broadcast_to(scale[:, None, None], (b, slots, n_uav)).ravel()
    lam = _initial(sched, a0, scenario) if lam0 is None else np.array(lam0, dtype=float)
    best, _ = bound_dp.dual(sched, lam, a0, dt, grad=False, age_cap=age_cap)
    best_lam = lam.copy()
    start, count = time.perf_counter(), 1

    class OutOfTime(Exception):
        pass

    def keep(v: np.ndarray, cur: np.ndarray) -> None:
        better = v > best
        best[better], best_lam[better] = v[better], cur[better]

    x, smoothed = lam.ravel() / unit, False  # the latest point, and whether it is unscored
    for stage in stages:
        tau = stage * float(scale.mean())

        def f(z: np.ndarray, tau: float = tau) -> tuple[float, np.ndarray]:
            nonlocal count, x, smoothed
            if budget_s is not None and time.perf_counter() - start > budget_s:
                raise OutOfTime
            cur = (z * unit).reshape(b, slots, n_uav)
            v, g = bound_dp.dual(sched, cur, a0, dt, tau=tau, age_cap=age_cap)
            count += 1
            x, smoothed = z.copy(), tau > 0.0
            if tau == 0.0:
                keep(v, cur)
            return -float(v.sum()), -(g.ravel() * unit)

        try:
            res = minimize(f, x, jac=True, method="L-BFGS-B", bounds=[(0.0, None)] * x.size,
                           options={"maxiter": iterations, "maxfun": iterations + 10,
                                    "maxcor": 20})
            x = res.x
        except OutOfTime:
            break
        if tau > 0.0:
            cur = (x * unit).reshape(b, slots, n_uav)
            keep(bound_dp.dual(sched, cur, a0, dt, grad=False, age_cap=age_cap)[0], cur)
            count, smoothed = count + 1, False
            if best.mean() < HOPELESS * floor.mean():
                break
    if smoothed:  # a smoothed stage's last point, scored by the exact dual
        cur = (x * unit).reshape(b, slots, n_uav)
        keep(bound_dp.dual(sched, cur, a0, dt, grad=False, age_cap=age_cap)[0], cur)
        count += 1
    return Solved(value=best, lam=best_lam, evaluations=count)


@dataclass
class BoundResult:
    """Per-episode lower bounds (K,), s: ``floor`` (rl.floor), ``bound`` (every policy) and
    ``hover_bound`` (policies whose UAVs hover where they start); floor <= bound <=
    hover_bound. ``dual``/``hover_dual``: the certified duals before the max with the floor."""

    floor: np.ndarray
    bound: np.ndarray
    hover_bound: np.ndarray
    dual: np.ndarray
    hover_dual: np.ndarray
    seconds: float

    def summary(self) -> dict:
        """Means over the episodes, for summary.json."""
        return {"floor_avg_aoi_mean": float(self.floor.mean()),
                "bound_avg_aoi_mean": float(self.bound.mean()),
                "hover_bound_avg_aoi_mean": float(self.hover_bound.mean())}


MAX_PAIRS = 50_000_000  # episodes x UAVs x sensors: the start distances held at once
MAX_STATES = 2_000_000_000  # episodes x sensors x slots^2 / 2: the DPs' states per evaluation


def too_large(scenario: Scenario, episodes: int) -> str | None:
    """Why the bound of ``episodes`` episodes of ``scenario`` is not computed (too large for
    one machine in reasonable time), or None."""
    sc = scenario
    pairs = episodes * sc.num_uavs * sc.num_sensors
    states = episodes * sc.num_sensors * sc.episode_slots ** 2 / 2
    if pairs > MAX_PAIRS:
        return (f"episodes x num_uavs x num_sensors = {pairs} is over {MAX_PAIRS}: the bound is"
                " not computed")
    if states > MAX_STATES:
        return (f"episodes x num_sensors x episode_slots^2 / 2 = {states:.0f} is over"
                f" {MAX_STATES}: the bound is not computed")
    return None


def _certified(dual: np.ndarray, floor: np.ndarray, scenario: Scenario) -> np.ndarray:
    """max(floor, dual), less the share of the dual's excess that the noise allowance's miss
    probability could cost: E >= P(no miss) max(floor, dual) + P(miss) floor."""
    miss = NOISE_MISS if scenario.sigma > 0 else 0.0
    top = np.maximum(floor, dual)
    return top - miss * (top - floor)


def episode_bounds(scenario: Scenario, aoi0: np.ndarray, start_pos: np.ndarray,
                   sensors: np.ndarray | None = None, *, budget_s: float | None = None
                   ) -> BoundResult:
    """The bounds of episodes with initial ages ``aoi0`` (K, J) and UAV starts ``start_pos``
    (K, I, 2); ``sensors`` default to the scenario's; ``budget_s`` a time limit per bound, if
    any."""
    clock = time.perf_counter()
    sensors = scenario_sensors(scenario) if sensors is None else np.asarray(sensors)
    aoi0, start_pos = np.asarray(aoi0, dtype=float), np.asarray(start_pos, dtype=float)
    floor = floor_of(aoi0, scenario).avg_aoi
    fly = solve(schedules(scenario, start_pos, sensors, flying=True), aoi0, scenario,
                budget_s=budget_s).value
    hover = solve(schedules(scenario, start_pos, sensors, flying=False), aoi0, scenario,
                  budget_s=budget_s).value
    bound = _certified(fly, floor, scenario)
    hover_bound = np.maximum(bound, _certified(hover, floor, scenario))
    return BoundResult(floor=floor, bound=bound, hover_bound=hover_bound, dual=fly,
                       hover_dual=hover, seconds=time.perf_counter() - clock)


def bounds_of(res: EvalResult, scenario: Scenario, *, budget_s: float | None = None
              ) -> BoundResult:
    """The bounds of an evaluation's own episodes (its ``initial_aoi`` and ``start_pos``)."""
    if res.initial_aoi is None or res.start_pos is None:
        raise ValueError("the evaluation holds no initial ages or start positions")
    return episode_bounds(scenario, res.initial_aoi, res.start_pos, res.sensors,
                          budget_s=budget_s)


def evaluation_bounds(scenario: Scenario, episodes: int, seed: int, *, batch_size: int = 64,
                      sensors: np.ndarray | None = None, budget_s: float | None = None
                      ) -> BoundResult:
    """The bounds of the very episodes ``evaluate(policy, scenario, episodes, seed,
    batch_size=...)`` scores (common random numbers)."""
    res = evaluate(Replay(), scenario, episodes, seed, batch_size=batch_size, sensors=sensors)
    return bounds_of(res, scenario, budget_s=budget_s)
