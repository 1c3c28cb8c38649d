"""Polling as a mean-field assignment (docs/model.md §4b): each slot, the UAV mass is matched to
the sensors by a transport linear program, and a UAV's gain is the program's dual potential.

The slot's program. Supply: the polling mass s_x = c I h^2 mean_k rho^k_x of the slot's PDE
steps (rho = m q(|v|), c the polling capacity), a UAV polls once per slot. Demand: every sensor
j is a histogram of ages, *bins* b holding the share m_jb of the episodes in which j has age
a_jb (``split``): R initial *age classes* (``age_classes``, the R quantiles of U[0, A0_max],
mass 1/R each) and one bin per slot k for the share refreshed in slot k (age s_k + slot, then
growing). A bin takes at most its share of polls, cap = m_jb per slot (one poll per sensor and
slot). Weights: a poll of bin (j, b) from x removes w = p_link(|x - y_j|) (a_jb - s_j) of age
(s_j the newest sample's expected age, 0 under generate-at-will). The program

    max sum_{x, jb} pi_{x, jb} w_{x, jb}  s.t.  sum_jb pi_{x, jb} <= s_x, sum_x pi_{x, jb} <= m_jb,

is a transportation problem; its dual has a price psi_jb >= 0 per bin and the potential
phi(x) = max(0, max_jb (w_{x, jb} - psi_jb)), the value of one more unit of polling mass at x
(the envelope theorem: dV/ds_x = phi_x). Where the program is degenerate the prices are the
least optimal ones (:func:`mfg.assignment_program.minimal_prices`), so phi_x is the left
derivative of V in s_x. That is the gain of a UAV at x in the game: the controller re-solves
the assignment with every UAV in it, so one UAV adds its marginal value to the assignment,
the mean-field limit of the learners' difference reward.

Why a histogram: a sensor polled with link probability p < 1 is afterwards a mixture, fresh
in the share p of the episodes and old in the rest, and the finite swarm sees which (it polls
the realised ages, so it re-polls a failed one next). One expected age per sensor (R = 1)
over-predicts the swarm's AoI by ~15% at the paper's scale (docs/model.md §4b); classes that
average a partial refresh into one expected age (the model before the bins) over-predicted it
by 24% from a depot off the sensors' centre (I = 30, normal sensors: 4.564 s against the
swarm's 3.679 s, where links from the depot are far below one), and the bins predict 3.641 s
against 3.665 s (docs/mfg.md). A bin's age is the same in all of its episodes, so the
histogram is the exact marginal law of each sensor's age under the program's polls.

Step per slot: bin b loses its refreshed mass pi_b = sum_x pi_{x, jb} p_link (at most m_jb),
which the slot's refresh bin gains; every age grows by a slot. The expected age is the
expectation of the simulator's recurrence, a <- (1 - r)(a + slot) + r (s + slot).

Two solvers of the program, ``temperature`` tau:
- tau = 0 (default): the exact program by the network simplex (POT's ``ot.emd``) on the
  bins that can matter (columns added until no excluded bin has a positive reduced weight:
  column generation, exact; an empty bin is no column);
- tau > 0: its entropic smoothing (relative entropy to s_x per cell) by log-domain Sinkhorn
  (dual block-coordinate ascent), which tends to the exact program as tau -> 0 (tested).

The class form (:mod:`mfg.sensor_classes`, ``solver.sensor_form``): P's columns are classes of
``counts`` sensors (a class grid's cell, its members' mean link), each with one sensor's bins;
a bin's capacity is ``count`` times its mass and its refreshed share the polls it receives
over ``count``; the mean age weighs the classes by their counts. With one sensor per class it
is the per-sensor model above.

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
from mfg.sensor_classes import class_links, make_classes
from mfg.sparse_matching import (
    DENSE_PROGRAM_ENTRIES,
    SparseLinks,
    best_bin_term,
    dense_rows,
    sparse_slot,
    undominated_bins,
)
from mfg.sparse_program import START_CAPACITY
from mfg.sparse_start import block_tiles
from mfg.system.channel import make_link_probability
from mfg.system.layouts import sensor_sampling_rates
from mfg.system.scenario import Scenario

REACHABLE_LINK = 1e-9  # a sensor no cell reaches with this link probability is unreachable
# A bin holding less of a sensor's episodes is no column of the program (its mass stays in the
# state and the expected age; a poll of it would remove < 1e-9 x 40 s): failed polls at links
# of 0.999 leave such bins by the hundred, 232 of the 411 columns of an n = 64 program at
# 1e-9 (513 at 1e-12, 9.1 against 11.9 s for the n = 64 solve, load 6).
MASS_FLOOR = 1e-9


@numba.njit(cache=True)
def c_transform(P: np.ndarray, order: np.ndarray, removable: np.ndarray, psi: np.ndarray
                ) -> np.ndarray:
    """(N,) phi(x) = max(0, max_{j, r} (P_xj removable_jr - psi_jr)): the dual potential on
    the PDE's cells. ``order`` (N, J): each cell's sensors by falling link probability. With
    psi >= 0 a sensor's terms are at most P_xj max_r removable_jr, so a cell's scan stops at
    the first sensor whose link times the largest removable age cannot beat the best term so
    far, skips a sensor whose own bound cannot, and scans only its undominated bins: the same
    maximum, exactly (the full scan over (N, J, R) took 2.7 of the 5 s an n = 128 iteration
    cost with 16 classes)."""
    n_cells, n_sensors = P.shape
    slopes, prices, counts = undominated_bins(removable, psi)
    top = slopes[:, 0]  # each sensor's largest removable age (0 where it has none)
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
            best = best_bin_term(p, slopes[j], prices[j], counts[j], best)
        phi[i] = best
    return phi


def c_transform_full(P: np.ndarray, removable: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """:func:`c_transform` by the plain scan over every (cell, sensor, bin): its reference."""
    terms = P[:, :, None] * removable[None] - psi[None]
    return np.maximum(terms.reshape(P.shape[0], -1).max(axis=1), 0.0)


def block_index(n: int, blocks: int) -> np.ndarray:
    """(n*n,) the assignment block of every PDE cell: ``blocks`` x ``blocks`` blocks of
    (nearly) equal size."""
    edges = (np.arange(n) * blocks) // n
    return (edges[:, None] * blocks + edges[None, :]).ravel()


@dataclass(frozen=True)
class MatchingAgeModel:
    """Sensors as histograms of ages, the per-slot assignment program and its prices (module
    docstring). The same interface as :class:`mfg.aging.AgeModel` where the solver needs one
    (``forward``, ``aoi_integral``, ``num_sensors``, ``sensors``), plus ``slot_prices``."""

    grid: Grid
    sensors: np.ndarray  # (J, 2)
    # (N, J) p_link from every PDE cell centre to every sensor; the class form's (N, M) links
    # to the classes in range (mfg.sparse_matching)
    P: np.ndarray | SparseLinks
    num_uavs: int
    slot: float
    age_classes: int = 16
    temperature: float = 0.0
    assignment_n: int = 8
    poll_capacity: float = 1.0
    sampling_rate: float | np.ndarray = 0.0
    steps_per_slot: int = 1
    slots: int = 40  # slots per episode: one refresh bin each
    # the class form (mfg.sensor_classes): P's columns are classes of ``counts`` (M,)
    # sensors, ``members`` (J,) every sensor's class; None: one column per sensor
    counts: np.ndarray | None = None
    members: np.ndarray | None = None
    class_n: int = 0  # the class grid's cells per side (0: the per-sensor form)
    # per slot, the bins the last solve used: the next solve's first candidates (the
    # equilibrium iteration re-solves each slot on a nearby density). A cache, not state:
    # the program's solution does not depend on it (column generation is exact)
    _warm: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def num_sensors(self) -> int:
        return self.sensors.shape[0]

    @property
    def num_classes(self) -> int:
        """Columns of P: the sensors, or their classes in the class form."""
        return self.P.shape[1]

    @property
    def form(self) -> str:
        return "sensors" if self.counts is None else "classes"

    @cached_property
    def _weights(self) -> np.ndarray:
        """(M,) sensors per column (ones in the per-sensor form: x * 1.0 is exact)."""
        return np.ones(self.num_classes) if self.counts is None else self.counts

    @property
    def blocks(self) -> int:
        return min(self.grid.n, self.assignment_n)

    @property
    def columns(self) -> int:
        """Age bins per sensor: the R initial classes, then one bin per slot for the share
        refreshed in that slot."""
        return self.age_classes + self.slots

    def initial_ages(self, initial_aoi_max: float) -> np.ndarray:
        """(2 J C,) the state at t = 0, ages then masses of every sensor's bins (sensor-major,
        bin j C + c): the R initial classes at the midpoints of R equal quantile bins of
        U[0, A0_max], mass 1/R each; the refresh bins empty."""
        R, C, J = self.age_classes, self.columns, self.num_classes
        ages, mass = np.zeros((J, C)), np.zeros((J, C))
        ages[:, :R] = np.maximum((np.arange(R) + 0.5) / R * initial_aoi_max, 1e-9)
        mass[:, :R] = 1.0 / R
        return np.concatenate([ages.ravel(), mass.ravel()])

    def split(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ages, masses), each (..., J, C), of states (..., 2 J C)."""
        shape = a.shape[:-1] + (2, self.num_classes, self.columns)
        both = a.reshape(shape)
        return both[..., 0, :, :], both[..., 1, :, :]

    def sensor_ages(self, a: np.ndarray) -> np.ndarray:
        """(..., J) each sensor's expected age, the mass-weighted mean over its bins (its
        class's, in the class form)."""
        ages, mass = self.split(a)
        mean = (ages * mass).sum(axis=-1)
        return mean if self.members is None else mean[..., self.members]

    def aoi_integral(self, a: np.ndarray) -> float:
        """slot x sum over slot ends of the mean age: what the simulator's score sums."""
        ends = a[self.steps_per_slot::self.steps_per_slot]
        if self.counts is None:
            return self.slot * float(np.sum(self.sensor_ages(ends).mean(axis=1)))
        ages, mass = self.split(ends)
        per_class = (ages * mass).sum(axis=-1)
        return self.slot * float(np.sum(per_class @ self.counts) / self.counts.sum())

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

    def _slots(self, steps: int, dt: float) -> int:
        S = self.steps_per_slot
        if steps % S or abs(dt * S - self.slot) > 1e-9 * self.slot:
            raise ValueError(f"{steps} steps of {dt:g} s are not whole slots of {S} steps of"
                             f" {self.slot:g} s")
        return steps // S

    def _solve(self, slot: int, w: np.ndarray, supply: np.ndarray, cap: np.ndarray,
               live: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(pi, psi) of the slot's program on the ``live`` bins (capacity their masses); the
        warm start is kept per slot over every bin (full indices)."""
        warm = self._warm.get(slot)
        if self.temperature > 0.0:
            psi0 = None if warm is None else warm[live]
            pi, psi = entropic_assignment(w, supply, cap, self.temperature, psi0)
            full = np.zeros(self.num_classes * self.columns)
            full[live] = psi
            self._warm[slot] = full
            return pi, psi
        start = None if warm is None else np.flatnonzero(np.isin(live, warm))
        pi, psi = exact_assignment(w, supply, cap, start if start is None or start.size
                                   else None)
        used = live[(psi > 0.0) | (pi.sum(axis=0) > 0.0)]
        self._warm[slot] = used if used.size else None
        return pi, psi

    def _block_links(self, cell_supply: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(supply (blocks²,), p (blocks², J)): each block's polling mass and link, its cells'
        supply-weighted mean (the plain mean where it is empty)."""
        agg = self._aggregate
        supply = agg @ cell_supply
        weights = np.where(agg.T @ (supply > 0) > 0, cell_supply, 1.0)
        return supply, (agg @ (weights[:, None] * self.P)) / (agg @ weights)[:, None]

    def _program(self, slot: int, cell_supply: np.ndarray, live: np.ndarray,
                 bin_class: np.ndarray, removable: np.ndarray, cap: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        """(each live bin's polls times their links, summed over the blocks; its price) of
        the slot's program: dense on the per-sensor links, and on the class form's sparse
        links where the program is small; else over the arcs in range
        (:mod:`mfg.sparse_program`)."""
        if not isinstance(self.P, SparseLinks):
            supply, p_block = self._block_links(cell_supply)
            busy = supply > 0
            p_live = p_block[busy][:, bin_class]
            pi, psi = self._solve(slot, p_live * removable, supply[busy], cap, live)
            return (pi * p_live).sum(axis=0), psi
        supply, links = self.P.block_links(cell_supply)
        busy = supply > 0
        if links.rows * len(live) <= DENSE_PROGRAM_ENTRIES:
            p_live = dense_rows(links, self.num_classes)[:, bin_class]
            pi, psi = self._solve(slot, p_live * removable, supply[busy], cap, live)
            return (pi * p_live).sum(axis=0), psi
        rows = np.flatnonzero(busy)
        # the arcs of this slot's last solve (the last Nash iteration's) alone start the
        # next; without them, each block's heaviest arcs
        warm = self._warm.get(("arcs", slot))
        start = START_CAPACITY if warm is None else 0.0
        if warm is not None:  # in this slot's rows and live bins
            r = np.minimum(np.searchsorted(rows, warm[0]), len(rows) - 1)
            b = np.minimum(np.searchsorted(live, warm[1]), len(live) - 1)
            ok = (rows[r] == warm[0]) & (live[b] == warm[1])
            warm = (r[ok], b[ok])
        refreshed, psi, used = sparse_slot(links, bin_class, removable, cap, supply[busy],
                                           self.num_classes, warm, start,
                                           block_tiles(rows, self.blocks))
        self._warm[("arcs", slot)] = (rows[used[0]], live[used[1]])
        return refreshed, psi

    def run(self, rho: np.ndarray, a0: np.ndarray, dt: float, gains: bool = False
            ) -> tuple[np.ndarray, np.ndarray]:
        """(states (K+1, 2 J C), prices (slots, J C)) under polling densities rho (K, N): each
        slot's program on the slot's mean supply and the bins' start ages and masses, then
        the step: a bin's refreshed mass moves to the slot's refresh bin, every age grows.
        With ``gains``, the gains (K, N) in place of the prices, each slot's as it is solved
        (every slot's prices held 0.85 GB at the 31.6 km region)."""
        K = rho.shape[0]
        slots, S = self._slots(K, dt), self.steps_per_slot
        if not (np.isfinite(a0).all() and np.isfinite(rho).all()):
            raise UserInputError("solver.polling = 'matching': the initial ages or the polling"
                                 " density hold NaN or infinite values (initial_aoi_max, the"
                                 " sensors' sampling rates)")
        if slots > self.slots:
            raise ValueError(f"{slots} slots, but the model has refresh bins for {self.slots}")
        J, C, R = self.num_classes, self.columns, self.age_classes
        sample = sample_ages(slots, self.slot, self.sampling_rate)  # (slots + 1,) or (.., J)
        weight = self._weights
        scale = self.poll_capacity * self.num_uavs * self.grid.h**2
        a = np.empty((K + 1, a0.shape[0]))
        a[0] = a0
        prices = None if gains else np.zeros((slots, J * C))
        g = np.empty((K, self.grid.size)) if gains else None
        sensor_of = np.repeat(np.arange(J), C)
        for slot in range(slots):
            k0 = slot * S
            ages, mass = (x.ravel() for x in self.split(a[k0]))
            s = np.broadcast_to(sample[slot], (J,))
            live = np.flatnonzero(mass > MASS_FLOOR)
            removable = np.maximum(ages[live] - s[sensor_of[live]], 0.0)
            count = weight[sensor_of[live]]  # a class's bin holds the share of count sensors
            refreshed, psi = self._program(slot, scale * rho[k0:k0 + S].mean(axis=0), live,
                                           sensor_of[live], removable, mass[live] * count)
            moved = np.minimum(refreshed / count, mass[live])
            if gains:
                full = np.zeros(J * C)
                full[live] = psi
                g[k0:k0 + S] = self._slot_gains(a[k0], full, sample[slot])
            else:
                prices[slot, live] = psi
            new_ages, new_mass = ages.reshape(J, C) + self.slot, mass.copy()
            new_mass[live] -= moved
            new_mass = new_mass.reshape(J, C)
            new_mass[:, R + slot] += np.bincount(sensor_of[live], moved, minlength=J)
            new_ages[:, R + slot] = s + self.slot
            a[k0 + 1:k0 + S] = a[k0]
            a[k0 + S] = np.concatenate([new_ages.ravel(), new_mass.ravel()])
        return a, g if gains else prices

    def forward(self, rho: np.ndarray, a0: np.ndarray, dt: float) -> np.ndarray:
        """Ages (K+1, J R) under polling densities rho (K, N)."""
        return self.run(rho, a0, dt)[0]

    def _slot_gains(self, state: np.ndarray, psi: np.ndarray, sample: np.ndarray
                    ) -> np.ndarray:
        """(N,) c phi(x) of one slot from its start state and its bins' prices (J C). An
        empty bin is no column of the program: it removes nothing."""
        ages, mass = self.split(state)
        s = np.broadcast_to(sample, (self.num_classes,))[:, None]
        removable = np.where(mass > MASS_FLOOR, np.maximum(ages - s, 0.0), 0.0)
        psi = psi.reshape(self.num_classes, self.columns)
        phi = (self.P.gains(removable, psi) if isinstance(self.P, SparseLinks)
               else c_transform(self.P, self._link_order, removable, psi))
        return self.poll_capacity * phi

    def ages_and_gains(self, rho: np.ndarray, a0: np.ndarray, dt: float
                       ) -> tuple[np.ndarray, np.ndarray]:
        """(ages (K+1, J R), gains (K, N)): the coupling of the Nash game in one pass."""
        return self.run(rho, a0, dt, gains=True)


def make_matching_model(scenario: Scenario, grid: Grid, sensors: np.ndarray, *,
                        age_classes: int, temperature: float, assignment_n: int,
                        steps_per_slot: int = 1, form: str = "sensors",
                        class_n: int = 0) -> MatchingAgeModel:
    """Link probabilities from every cell to every sensor (``form = "sensors"``) or to every
    class of an ``class_n`` x ``class_n`` class grid (``"classes"``, its members' mean link:
    :mod:`mfg.sensor_classes`), computed once. A scenario in which no sensor is reachable
    (p_link below :data:`REACHABLE_LINK` from every cell) has nothing to assign: refused,
    naming the channel settings that decide it."""
    sensors = np.asarray(sensors, dtype=float)
    rates = sensor_sampling_rates(scenario)
    if form == "classes":
        classes = make_classes(sensors, scenario.area, class_n)
        blocks = min(grid.n, assignment_n)
        P = SparseLinks.build(class_links(scenario, grid, sensors, classes),
                              block_index(grid.n, blocks), blocks * blocks)
        counts, members = classes.counts, classes.members
        first = np.zeros(classes.num_classes, dtype=np.int64)
        first[members[::-1]] = np.arange(len(members))[::-1]  # a member of every class
        rates = rates[first]  # one rate for all (sensor_classes.pick_form)
    else:
        d = np.linalg.norm(grid.points[:, None, :] - sensors[None, :, :], axis=2)
        with np.errstate(under="ignore"):  # a link that underflows is a link that fails: 0
            P = make_link_probability(scenario)(d)
        counts, members = None, None
    if not np.any((P.p if form == "classes" else P) >= REACHABLE_LINK):
        ch = scenario.channel
        raise UserInputError(
            f"solver.polling = 'matching': no sensor is reachable (p_link < {REACHABLE_LINK:g}"
            f" from every cell to all {sensors.shape[0]} sensors with channel.tx_power_dbm ="
            f" {ch.tx_power_dbm:g}, channel.threshold_db = {ch.threshold_db:g}, altitude ="
            f" {scenario.altitude:g}): the assignment is empty; raise the power or lower the"
            " threshold")
    return MatchingAgeModel(grid, sensors, P, scenario.num_uavs, scenario.slot, age_classes,
                            temperature, assignment_n, scenario.poll_capacity, rates,
                            steps_per_slot, scenario.episode_slots, counts, members,
                            class_n if form == "classes" else 0)
