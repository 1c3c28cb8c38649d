"""Consistency of the two halves (docs/model.md §5), as the swarm grows.

**Density** (:func:`density_error_vs_swarm_size`): with the feedback v* frozen, the simulator's
density approaches the PDE's like I^(-1/2).

For each swarm size I, R independent swarms of I UAVs fly v* in the simulator (one batched run);
their final positions are binned on a coarse ``nbin`` × ``nbin`` grid and compared with the PDE's
final cell masses on the same bins. The error of one swarm is the Euclidean norm of the mass
difference; the reported error is its root mean square over the R swarms, so that
error² = bias² + variance / I exactly for a histogram: the slope of log error against log I is
−1/2 wherever the PDE's discretisation bias is below the sampling error.

**Average AoI** (:func:`aoi_gap_vs_swarm_size`): with the polling capacity per UAV scaled as
c = I_ref / I, the simulator's average AoI approaches the PDE's. Why the gap must vanish: with
UAVs at x_i polling sensor j with probabilities π_ij(x_i) fixed by the PDE's expected ages
(``MFGPolicy(polling="expected")``), sensor j escapes refresh in a slot with probability
Π_i (1 − c s_ij), s_ij = q p_link π_ij the success chance of a poll that is made. As c → 0 with
I c = I_ref fixed this tends to exp(−c Σ_i s_ij) (the Poisson limit; the error is O(c) = O(1/I)),
and c Σ_i s_ij = I_ref · (1/I) Σ_i s_ij → I_ref ∫ m s_j dx = κ_j Δt by the law of large numbers
(the empirical positions tend to m; fluctuations O(I^(-1/2)), whose effect on the mean age is
O(1/I) by Jensen). Then E[A_j] follows E[A'] = e^{−κ_j Δt} E[A] + Δt, which is the PDE's age step
(:mod:`mfg.aging`, stepped at slot ends with the slot's summed exposure). So the PDE solved
once, with num_uavs = I_ref and poll_capacity = 1, is the mean-field limit of every
(I, c = I_ref / I): the gap falls like 1/I down to what the PDE's own discretisation leaves
(its numerical diffusion).

Time pairing: the simulator scores the mean over slots k = 1..K of the slot-end mean age; the
PDE's average is taken at the same times, t = k Δt (``aoi[per_slot::per_slot]``), which is its
``social_cost``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from compare.evaluation.density import bin_positions
from compare.stats import loglog_fit, mean_ci95
from mfg.runs.config import UserInputError
from mfg.solution_file import SavedSolution
from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.evaluate import episode_rngs, evaluate, run_episodes
from rl.mfg_policy import MFGPolicy


@dataclass(frozen=True)
class DensityErrorRow:
    num_uavs: int
    swarms: int
    rms_error: float  # RMS over swarms of ||sim masses - PDE masses||_2
    bias: float  # ||mean sim masses - PDE masses||_2


def coarse_masses(m: np.ndarray, length: float, nbin: int) -> np.ndarray:
    """(nbin, nbin) masses of an (n, n) density, n a multiple of nbin."""
    n = m.shape[-1]
    if n % nbin:
        raise UserInputError(f"nbin = {nbin} must divide the PDE grid size n = {n}")
    k = n // nbin
    return (m * (length / n) ** 2).reshape(nbin, k, nbin, k).sum(axis=(1, 3))


def density_error_vs_swarm_size(solution: SavedSolution, scenario: Scenario, sizes: list[int], *,
                                agents_per_size: int = 200_000, max_swarms: int = 400,
                                nbin: int = 4, seed: int = 0) -> list[DensityErrorRow]:
    """The error of the final density for each swarm size (see the module docstring)."""
    target = coarse_masses(solution.m[-1], scenario.area, nbin)
    rows = []
    for size in sizes:
        sc = dataclasses.replace(scenario, num_uavs=size)
        swarms = int(min(max_swarms, max(2, agents_per_size // size)))
        core = SwarmCore(sc, swarms, sensors=solution.sensors)
        env_rng, policy_rng = episode_rngs(seed + size)
        run_episodes(MFGPolicy(solution), core, env_rng, policy_rng)
        masses = np.stack([bin_positions(p, nbin, sc.area) * (sc.area / nbin) ** 2
                           for p in core.state.pos])
        diff = masses - target
        rows.append(DensityErrorRow(
            num_uavs=size, swarms=swarms,
            rms_error=float(np.sqrt(np.mean(np.sum(diff**2, axis=(1, 2))))),
            bias=float(np.sqrt(np.sum(diff.mean(axis=0) ** 2)))))
    return rows


@dataclass(frozen=True)
class AoIGapRow:
    num_uavs: int
    poll_capacity: float  # reference_uavs / num_uavs
    episodes: int
    sim_aoi: float  # simulator's average AoI, mean over episodes, s
    sim_ci95: float  # half-width of its 95% confidence interval, s
    pde_aoi: float  # the PDE's average AoI at the slot ends, s
    gap: float  # sim_aoi - pde_aoi, s


def pde_average_aoi(solution: SavedSolution, episode_slots: int) -> float:
    """The PDE's average AoI at the slot ends t = k Δt, k = 1..K (the simulator's times)."""
    steps = len(solution.t) - 1
    if steps % episode_slots:
        raise UserInputError(f"the solution's {steps} steps are not a whole number per slot of"
                             f" episode_slots = {episode_slots}")
    per_slot = steps // episode_slots
    return float(solution.aoi[per_slot::per_slot].mean())


def aoi_gap_vs_swarm_size(solution: SavedSolution, scenario: Scenario, sizes: list[int], *,
                          reference_uavs: int, episodes: int = 200,
                          max_agents_per_batch: int = 50_000, temperature: float = 1.0,
                          seed: int = 0) -> list[AoIGapRow]:
    """Simulator against PDE average AoI for each swarm size I, with poll_capacity =
    reference_uavs / I (module docstring). ``solution`` must be solved for ``scenario`` with
    num_uavs = reference_uavs and poll_capacity = 1 (and polling temperature ``temperature``);
    each size runs ``episodes`` seeded episodes, in batches of at most
    ``max_agents_per_batch`` UAVs, flown by ``MFGPolicy(polling="expected")``."""
    if scenario.num_uavs != reference_uavs or scenario.poll_capacity != 1.0:
        raise UserInputError(
            f"the scenario must be the solution's: num_uavs = {scenario.num_uavs} and"
            f" poll_capacity = {scenario.poll_capacity:g}, allowed num_uavs = reference_uavs ="
            f" {reference_uavs} and poll_capacity = 1 (the sizes set both)")
    small = [i for i in sizes if i < reference_uavs]
    if small:
        raise UserInputError(f"sizes: I = {small[0]} is out of range: allowed [reference_uavs"
                             f" = {reference_uavs}, 100000] (poll_capacity = reference_uavs / I"
                             " must be at most 1)")
    pde = pde_average_aoi(solution, scenario.episode_slots)
    policy = MFGPolicy(solution, polling="expected", temperature=temperature)
    rows = []
    for size in sizes:
        sc = dataclasses.replace(scenario, num_uavs=size, poll_capacity=reference_uavs / size)
        res = evaluate(policy, sc, episodes, seed + size, sensors=solution.sensors,
                       batch_size=max(1, min(episodes, max_agents_per_batch // size)))
        mean, half = mean_ci95(res.avg_aoi)
        rows.append(AoIGapRow(num_uavs=size, poll_capacity=sc.poll_capacity, episodes=episodes,
                              sim_aoi=mean, sim_ci95=half, pde_aoi=pde, gap=mean - pde))
    return rows


def fitted_slope(x: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of log y against log x (:func:`compare.stats.loglog_fit`)."""
    return loglog_fit(x, y).slope
