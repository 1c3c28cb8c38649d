"""The population of the mean-field game: its flow (m, rho = m q(|v|), E = m |v|^2) over the
PDE steps, the flow of a feedback policy, and mixtures of populations (docs/model.md §4).

Every cost and every coupling of :mod:`mfg.nash` and :mod:`mfg.cooperative` is linear in the
flow, so (donor-cell transports) a mixture of policies is a convex combination of flows; with
muscl transport the step depends on the population, and a mixture is played as its
mass-weighted mean velocity (:func:`mix_populations`). What this module reads of a problem is
:class:`PopulationProblem` (:class:`mfg.nash.Problem` is one).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from mfg.grid import Grid
from mfg.system.scenario import Scenario
from mfg.transport import Transport


class PopulationProblem(Protocol):
    """What a population's flow needs of a solve: the start m0, the FPK, the scenario (speed
    penalty, v_max), the transport and the densities a step's velocity acts on."""

    scenario: Scenario
    m0: np.ndarray

    @property
    def transport(self) -> Transport: ...

    def fpk(self, m0: np.ndarray, vx: np.ndarray, vy: np.ndarray, **kwargs) -> np.ndarray: ...

    def acting(self, m: np.ndarray) -> np.ndarray: ...


def initial_density(scenario: Scenario, grid: Grid) -> np.ndarray:
    """m0: uniform over the area, or the depot's Gaussian (cell averages, mass one)."""
    if scenario.uav_start == "uniform":
        return np.full((grid.n, grid.n), 1.0 / scenario.area**2)
    s2 = scenario.depot_std**2
    cx, cy = scenario.area * scenario.depot_x, scenario.area * scenario.depot_y  # fractions of L
    with np.errstate(under="ignore"):  # far cells of a tight depot hold exactly zero mass
        m0 = grid.cell_average(lambda x, y: np.exp(
            -((x - cx) ** 2 + (y - cy) ** 2) / (2 * s2)))
        return m0 / (m0.sum() * grid.h**2)  # (and a cell near that edge may round to zero)

@dataclass
class Flow:
    """Population flow: m (K+1, n, n), rho = m q(|v|) and E = m |v|^2 (K, n, n); with muscl
    transport also the population's velocity (vx, vy) (K, n, n), from which (with m) the
    flux factors of every UAV's step are frozen."""

    m: np.ndarray
    rho: np.ndarray
    energy: np.ndarray
    vx: np.ndarray | None = None
    vy: np.ndarray | None = None

    def mix(self, other: Flow, w: float) -> Flow:
        """(1 - w) self + w other: the flow of a population mixing the two (donor-cell
        transports, whose steps are linear in the population)."""
        return Flow(*(a + w * (b - a) for a, b in ((self.m, other.m), (self.rho, other.rho),
                                                   (self.energy, other.energy))))

    def population(self, acting: Callable[[np.ndarray], np.ndarray]):
        """(m, vx, vy) on the acting densities: what the muscl flux factors are frozen from."""
        return None if self.vx is None else (acting(self.m), self.vx, self.vy)


def policy_flow(problem: PopulationProblem, vx: np.ndarray, vy: np.ndarray,
                against: Flow | None = None) -> Flow:
    """The flow of a feedback policy: FPK from m0, then the polling and energy densities.
    ``against`` (muscl): the flow of one UAV (or a vanishing group) playing the policy in
    that population, whose steps use the population's frozen flux factors; without it the
    whole population plays the policy (its own factors)."""
    if against is not None and against.vx is not None:
        m = problem.fpk(problem.m0, vx, vy, population=against.population(problem.acting))
    else:
        m = problem.fpk(problem.m0, vx, vy)
    energy = vx * vx
    energy += vy * vy
    rho = energy * (-problem.scenario.channel.speed_penalty / problem.scenario.v_max**2)
    rho += 1.0
    acting = problem.acting(m)
    rho *= acting  # m q(|v|)
    energy *= acting  # m |v|^2
    if problem.transport.population_dependent:
        return Flow(m, rho, energy, vx, vy)
    return Flow(m, rho, energy)


def mix_populations(problem: PopulationProblem, current: Flow, best: Flow, w: float) -> Flow:
    """The population after moving a share w towards the best response. Donor-cell
    transports: the convex combination of the two flows. Muscl: its steps depend on the
    population (the flux factors), so a mixture of flows is not the flow of any policy; the
    population plays the mass-weighted mean velocity instead, and its flow is recomputed, so
    that every iterate is a policy's own flow and its exploitability is exact."""
    if current.vx is None:
        return current.mix(best, w)
    if w == 1.0:
        return best
    mass_a, mass_b = problem.acting(current.m), problem.acting(best.m)
    mass = (1 - w) * mass_a + w * mass_b
    safe = np.where(mass > 0.0, mass, 1.0)
    vx = ((1 - w) * mass_a * current.vx + w * mass_b * best.vx) / safe
    vy = ((1 - w) * mass_a * current.vy + w * mass_b * best.vy) / safe
    return policy_flow(problem, vx, vy)
