"""Polling as a mean-field assignment (docs/model.md §4b): each slot, the UAV mass is matched to
the sensors by a transport linear program, and a UAV's gain is the program's dual potential.

The slot's program. Supply: the polling mass s_x = c I h^2 mean_k rho^k_x of the slot's PDE
steps (rho = m q(|v|), c the polling capacity), a UAV polls once per slot. Demand: every sensor
j is split into R *age classes* r (``age_classes``), class (j, r) holding the share 1/R of the
episodes in which j started with age in the r-th quantile of U[0, A0_max]; a class takes at
most its share of polls, cap = 1/R per slot (one poll per sensor and slot). Weights: a poll of
class (j, r) from x removes w = p_link(|x - y_j|) (a_jr - s_j) of age (s_j the newest sample's
expected age, 0 under generate-at-will). The program

    max sum_{x, jr} pi_{x, jr} w_{x, jr}  s.t.  sum_jr pi_{x, jr} <= s_x, sum_x pi_{x, jr} <= 1/R,

is a transportation problem; its dual has a price psi_jr >= 0 per class and the potential
phi(x) = max(0, max_jr (w_{x, jr} - psi_jr)), the value of one more unit of polling mass at x
(the envelope theorem: dV/ds_x = phi_x). Where the program is degenerate the prices are the
least optimal ones (:func:`mfg.assignment_program.minimal_prices`), so phi_x is the left
derivative of V in s_x. That is the gain of a UAV at x in the game: the controller re-solves
the assignment with every UAV in it, so one UAV adds its marginal value to the assignment,
the mean-field limit of the learners' difference reward.

Why classes: a sensor refreshed with probability r is afterwards a mixture of fresh and old,
and one expected age per sensor cannot hold a mixture; the assignment refreshes the oldest
first, so a model with every sensor at its mean initial age (R = 1) over-predicts the swarm's
AoI by ~15% (docs/model.md §4b). With classes the program refreshes whole classes.

Ages step per slot as the expectation of the simulator's recurrence, a <- (1 - r)(a + slot) +
r (s + slot), with the refreshed share r_jr = R sum_x pi_{x, jr} p_link <= 1.

Two solvers of the program, ``temperature`` tau:
- tau = 0 (default): the exact program by the network simplex (POT's ``ot.emd``) on the
  classes that can matter (columns added until no excluded class has a positive reduced
  weight: column generation, exact);
- tau > 0: its entropic smoothing (relative entropy to s_x per cell) by log-domain Sinkhorn
  (dual block-coordinate ascent), which tends to the exact program as tau -> 0 (tested).

The program runs on an assignment grid of at most ``assignment_n`` cells per side (blocks of
the PDE's cells; the weights of a block are its cells' supply-weighted link probabilities, so
a block's polls split over its cells in proportion to their supply), and phi is evaluated on
the PDE's cells from the prices (the c-transform above).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numba
import numpy as np
import scipy.sparse as sp

from mfg.aging import sample_ages
from mfg.assignment_program import entropic_assignment, exact_assignment
from mfg.grid import Grid
from mfg.runs.config import UserInputError
from mfg.system.channel import make_link_probability
from mfg.system.layouts import sensor_sampling_rates
from mfg.system.scenario import Scenario

REACHABLE_LINK = 1e-9  # a sensor no cell reaches with this link probability is unreachable


@numba.njit(cache=True)
def c_transform(P: np.ndarray, order: np.ndarray, removable: np.ndarray, psi: np.ndarray
                ) -> np.ndarray:
    """(N,) phi(x) = max(0, max_{j, r} (P_xj removable_jr - psi_jr)): the dual potential on
    the PDE's cells. ``order`` (N, J): each cell's sensors by falling link probability. With
    psi >= 0 a sensor's terms are at most P_xj max_r removable_jr, so a cell's scan stops at
    the first sensor whose link times the largest removable age cannot beat the best term so
    far, and skips a sensor whose own bound cannot: the same maximum, exactly (the full scan
    over (N, J, R) took 2.7 of the 5 s an n = 128 iteration cost with 16 classes)."""
    n_cells, n_sensors = P.shape
    n_classes = removable.shape[1]
    top = np.zeros(n_sensors)  # each sensor's largest removable age
    for j in range(n_sensors):
        for r in range(n_classes):
            top[j] = max(top[j], removable[j, r])
    top_all = top.max()
    phi = np.zeros(n_cells)
    for i in range(n_cells):
        best = 0.0
        for k in range(n_sensors):
            j = order[i, k]
            p = P[i, j]
            if p * top_all <= best:  # no later sensor (no larger link) can beat it
                break
            if p * top[j] <= best:
                continue
            for r in range(n_classes):
                v = p * removable[j, r] - psi[j, r]
                if v > best:
                    best = v
        phi[i] = best
    return phi


def block_index(n: int, blocks: int) -> np.ndarray:
    """(n*n,) the assignment block of every PDE cell: ``blocks`` x ``blocks`` blocks of
    (nearly) equal size."""
    edges = (np.arange(n) * blocks) // n
    return (edges[:, None] * blocks + edges[None, :]).ravel()


@dataclass(frozen=True)
class MatchingAgeModel:
    """Sensors as age classes, the per-slot assignment program and its prices (module
    docstring). The same interface as :class:`mfg.aging.AgeModel` where the solver needs one
    (``forward``, ``aoi_integral``, ``num_sensors``, ``sensors``), plus ``slot_prices``."""

    grid: Grid
    sensors: np.ndarray  # (J, 2)
    P: np.ndarray  # (N, J) p_link from every PDE cell centre to every sensor
    num_uavs: int
    slot: float
    age_classes: int = 16
    temperature: float = 0.0
    assignment_n: int = 8
    poll_capacity: float = 1.0
    sampling_rate: float | np.ndarray = 0.0
    steps_per_slot: int = 1
    # per slot, the classes the last solve used: the next solve's first candidates (the
    # equilibrium iteration re-solves each slot on a nearby density). A cache, not state:
    # the program's solution does not depend on it (column generation is exact)
    _warm: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def num_sensors(self) -> int:
        return self.sensors.shape[0]

    @property
    def num_classes(self) -> int:
        return self.num_sensors * self.age_classes

    @property
    def blocks(self) -> int:
        return min(self.grid.n, self.assignment_n)

    def initial_ages(self, initial_aoi_max: float) -> np.ndarray:
        """(J R,) class ages at t = 0: the midpoints of R equal quantile bins of U[0, A0_max],
        sensor-major (class j R + r)."""
        mids = (np.arange(self.age_classes) + 0.5) / self.age_classes * initial_aoi_max
        return np.tile(np.maximum(mids, 1e-9), self.num_sensors)

    def sensor_ages(self, a: np.ndarray) -> np.ndarray:
        """(..., J) each sensor's expected age, the mean over its classes."""
        return a.reshape(a.shape[:-1] + (self.num_sensors, self.age_classes)).mean(axis=-1)

    def aoi_integral(self, a: np.ndarray) -> float:
        """slot x sum over slot ends of the mean age: what the simulator's score sums."""
        return self.slot * float(np.sum(a[self.steps_per_slot::self.steps_per_slot].mean(axis=1)))

    @cached_property
    def _link_order(self) -> np.ndarray:
        """(N, J) every cell's sensors by falling link probability: the scan order of
        :func:`c_transform`, built once."""
        return np.argsort(-self.P, axis=1, kind="stable").astype(np.int32)

    @cached_property
    def _aggregate(self) -> sp.csr_matrix:
        """(blocks², N) sums over each assignment block's cells, built once."""
        n, nb = self.grid.n, self.blocks
        block = block_index(n, nb)
        return sp.csr_matrix((np.ones(n * n), (block, np.arange(n * n))), shape=(nb * nb, n * n))

    def _class_sample_ages(self, sample: np.ndarray, slot: int) -> np.ndarray:
        """(J R,) each class's newest-sample age s at ``slot``'s start, from ``sample`` =
        :func:`~mfg.aging.sample_ages` of the slots (a number or one per sensor for each)."""
        return np.repeat(np.broadcast_to(sample[slot], (self.num_sensors,)), self.age_classes)

    def _slots(self, steps: int, dt: float) -> int:
        S = self.steps_per_slot
        if steps % S or abs(dt * S - self.slot) > 1e-9 * self.slot:
            raise ValueError(f"{steps} steps of {dt:g} s are not whole slots of {S} steps of"
                             f" {self.slot:g} s")
        return steps // S

    def _solve(self, slot: int, w: np.ndarray, supply: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
        cap = np.full(w.shape[1], 1.0 / self.age_classes)
        if self.temperature > 0.0:
            pi, psi = entropic_assignment(w, supply, cap, self.temperature,
                                          self._warm.get(slot))
            self._warm[slot] = psi
            return pi, psi
        pi, psi = exact_assignment(w, supply, cap, self._warm.get(slot))
        used = np.flatnonzero((psi > 0.0) | (pi.sum(axis=0) > 0.0))
        self._warm[slot] = used if used.size else None
        return pi, psi

    def run(self, rho: np.ndarray, a0: np.ndarray, dt: float
            ) -> tuple[np.ndarray, np.ndarray]:
        """(ages (K+1, J R), prices (slots, J R)) under polling densities rho (K, N): each
        slot's program on the slot's mean supply and its start ages, then the age step."""
        K = rho.shape[0]
        slots, S = self._slots(K, dt), self.steps_per_slot
        if not (np.isfinite(a0).all() and np.isfinite(rho).all()):
            raise UserInputError("solver.polling = 'matching': the initial ages or the polling"
                                 " density hold NaN or infinite values (initial_aoi_max, the"
                                 " sensors' sampling rates)")
        agg, R = self._aggregate, self.age_classes
        sample = sample_ages(slots, self.slot, self.sampling_rate)  # (slots + 1,) or (.., J)
        scale = self.poll_capacity * self.num_uavs * self.grid.h**2
        a = np.empty((K + 1, a0.shape[0]))
        a[0] = a0
        prices = np.empty((slots, a0.shape[0]))
        for slot in range(slots):
            k0 = slot * S
            cell_supply = scale * rho[k0:k0 + S].mean(axis=0)  # (N,)
            supply = agg @ cell_supply
            # a block's link: its cells' supply-weighted mean (plain mean where it is empty)
            weights = np.where(agg.T @ (supply > 0) > 0, cell_supply, 1.0)
            p_block = np.repeat((agg @ (weights[:, None] * self.P)) / (agg @ weights)[:, None],
                                R, axis=1)  # (blocks, J R)
            s = self._class_sample_ages(sample, slot)
            removable = np.maximum(a[k0] - s, 0.0)
            busy = supply > 0
            pi_b, psi = self._solve(slot, p_block[busy] * removable, supply[busy])
            refreshed = np.minimum(R * (pi_b * p_block[busy]).sum(axis=0), 1.0)
            prices[slot] = psi
            a[k0 + 1:k0 + S] = a[k0]
            a[k0 + S] = (1.0 - refreshed) * (a[k0] + self.slot) + refreshed * (s + self.slot)
        return a, prices

    def forward(self, rho: np.ndarray, a0: np.ndarray, dt: float) -> np.ndarray:
        """Ages (K+1, J R) under polling densities rho (K, N)."""
        return self.run(rho, a0, dt)[0]

    def gains(self, a: np.ndarray, prices: np.ndarray, dt: float) -> np.ndarray:
        """(K, N) the gain c phi(x) of a UAV at every PDE cell during each step: the dual
        potential of its slot's program (the capacity c included: a poll is made with
        probability c), the same for every step of a slot."""
        K = a.shape[0] - 1
        slots, S = self._slots(K, dt), self.steps_per_slot
        R = self.age_classes
        sample = sample_ages(slots, self.slot, self.sampling_rate)
        g = np.empty((K, self.grid.size))
        for slot in range(slots):
            k0 = slot * S
            s = self._class_sample_ages(sample, slot)
            removable = np.maximum(a[k0] - s, 0.0).reshape(self.num_sensors, R)
            psi = prices[slot].reshape(self.num_sensors, R)
            g[k0:k0 + S] = self.poll_capacity * c_transform(self.P, self._link_order,
                                                            removable, psi)
        return g

    def ages_and_gains(self, rho: np.ndarray, a0: np.ndarray, dt: float
                       ) -> tuple[np.ndarray, np.ndarray]:
        """(ages (K+1, J R), gains (K, N)): the coupling of the Nash game in one pass."""
        a, prices = self.run(rho, a0, dt)
        return a, self.gains(a, prices, dt)


def make_matching_model(scenario: Scenario, grid: Grid, sensors: np.ndarray, *,
                        age_classes: int, temperature: float, assignment_n: int,
                        steps_per_slot: int = 1) -> MatchingAgeModel:
    """Link probabilities from every cell to every sensor, computed once. A scenario in which
    no sensor is reachable (p_link below :data:`REACHABLE_LINK` from every cell) has nothing
    to assign: refused, naming the channel settings that decide it."""
    p_link = make_link_probability(scenario)
    d = np.linalg.norm(grid.points[:, None, :] - sensors[None, :, :], axis=2)
    with np.errstate(under="ignore"):  # a link that underflows is a link that fails: 0
        P = p_link(d)
    if not np.any(P >= REACHABLE_LINK):
        ch = scenario.channel
        raise UserInputError(
            f"solver.polling = 'matching': no sensor is reachable (p_link < {REACHABLE_LINK:g}"
            f" from every cell to all {sensors.shape[0]} sensors with channel.tx_power_dbm ="
            f" {ch.tx_power_dbm:g}, channel.threshold_db = {ch.threshold_db:g}, altitude ="
            f" {scenario.altitude:g}): the assignment is empty; raise the power or lower the"
            " threshold")
    return MatchingAgeModel(grid, np.asarray(sensors, dtype=float), P,
                            scenario.num_uavs, scenario.slot, age_classes, temperature,
                            assignment_n, scenario.poll_capacity,
                            sensor_sampling_rates(scenario), steps_per_slot)
