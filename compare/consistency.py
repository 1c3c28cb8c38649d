"""Consistency of the two halves (MODEL.md §5): with the feedback v* frozen, the simulator's
density approaches the PDE's as the swarm grows, like I^(-1/2).

For each swarm size I, R independent swarms of I UAVs fly v* in the simulator (one batched run);
their final positions are binned on a coarse ``nbin`` × ``nbin`` grid and compared with the PDE's
final cell masses on the same bins. The error of one swarm is the Euclidean norm of the mass
difference; the reported error is its root mean square over the R swarms, so that
error² = bias² + variance / I exactly for a histogram: the slope of log error against log I is
−1/2 wherever the PDE's discretisation bias is below the sampling error.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from compare.density import bin_positions
from compare.mfg_policy import MFGPolicy, Solution
from mfg.config import UserInputError
from mfg.scenario import Scenario
from rl.core import SwarmCore
from rl.evaluate import episode_rngs, run_episodes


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


def density_error_vs_swarm_size(solution: Solution, scenario: Scenario, sizes: list[int], *,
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


def fitted_slope(x: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of log y against log x."""
    return float(np.polyfit(np.log(np.asarray(x, float)), np.log(np.asarray(y, float)), 1)[0])
