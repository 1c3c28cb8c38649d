"""Sensors as a density: the class form of the matching model (docs/performance.md, "Large
swarms: the class form").

The matching model (:mod:`mfg.matching`) keeps, per sensor, a histogram of ages (R initial
age classes and one bin per slot) and a column of the slot's transport program per bin, so
its cost grows with J. Sensors in one cell of a *class grid* are exchangeable once they share
their link: a class is a cell's sensors, its bins are those of one sensor (the R initial age
classes of mass 1/R each, then the refresh bins), and each bin's column has the capacity of
``count`` sensors (a poll refreshes one sensor of the class). The program and the age step
are then the per-sensor ones on the classes, weighted by their counts, and a solve's cost
depends on the grids and the classes, not on J (nor on I: the UAVs were a density already).

The class's link from a cell x is the mean of its members' links p_link(|x - y_j|), so the
polls the class receives are those its members would receive on average. What is exact:
sensors that share a position (or a link from every cell) are exchangeable, and the class of k
of them gives the same program, prices, gains and predicted AoI as the k sensors one by one
(tested). What is approximate: members at different positions get their class's mean link;
the error falls with the class cell against the radio range (the distance at which p_link
falls to 1/2). The automatic class grid is the PDE's (:func:`auto_class_n`): no coarser, or
the program's prices jump with the classes' sizes and the equilibrium iteration stalls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from mfg.grid import Grid
from mfg.runs.config import UserInputError
from mfg.system.channel import make_link_probability
from mfg.system.layouts import sensor_sampling_rates
from mfg.system.scenario import Scenario

SENSOR_FORMS = ("auto", "sensors", "classes")  # solver.sensor_form
# the automatic PDE grid (solver.n = 0): 32 cells per side, or cells of at most 1/4 of the
# half-link distance where the field is larger (beyond 4.2 km at the paper's channel)
GRID_CELL_OF_HALF_LINK = 1.0 / 4.0
DEFAULT_GRID_N, MAX_GRID_N = 32, 512
# the automatic assignment grid (solver.assignment_n = 0): 8 blocks per side, or blocks of at
# most 3/4 of the half-link distance where the field is larger (beyond 3.2 km at the paper's
# channel): a block pools its UAVs into one supply, so a block wider than the radio range
# pools UAVs that cannot reach the same sensors (at 7,071 m 8 x 8 blocks of 884 m predicted
# 1.55x the swarm's AoI; on 3,162 m blocks of 395 m predict within 1.3%)
BLOCK_OF_HALF_LINK = 3.0 / 4.0
DEFAULT_ASSIGNMENT_N, MAX_ASSIGNMENT_N = 8, 128
MAX_CLASS_N = 4096  # solver.class_n's range
# a class's link is computed from the cells where p_link exceeds this share of its top
# (2.9 km at the paper's channel); beyond, it is 0
NEGLIGIBLE_LINK = 1e-12


def link_distance(scenario: Scenario, fraction: float) -> float:
    """The horizontal distance at which p_link falls to ``fraction`` of its value straight
    below the UAV; p_link falls with the distance, so a bisection finds it (the whole field
    where no link exists: the matching model refuses that scenario)."""
    link = make_link_probability(scenario)

    def p_link(d: float) -> float:
        with np.errstate(under="ignore"):  # a link that underflows is a link that fails: 0
            return float(link(np.array([d]))[0])

    target = fraction * p_link(0.0)
    if target <= 0.0:
        return float(scenario.area)
    lo, hi = 0.0, max(scenario.area, 1.0)
    while p_link(hi) > target and hi < 1e9:
        hi *= 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if p_link(mid) > target else (lo, mid)
    return 0.5 * (lo + hi)


def half_link_distance(scenario: Scenario) -> float:
    """The distance at which p_link halves (1/2 where it is ~1 below the UAV, as at the
    paper's channel: 531 m): the radio range the grids must resolve."""
    return link_distance(scenario, 0.5)


def auto_grid_n(scenario: Scenario) -> int:
    """PDE cells per side: :data:`DEFAULT_GRID_N`, or the fewest whose cell is at most
    :data:`GRID_CELL_OF_HALF_LINK` of the half-link distance where that is more (at most
    :data:`MAX_GRID_N`): a UAV's gain changes over the radio range, which the grid must
    resolve (the paper's 1 km field: 31 m cells against 133 m)."""
    cell = GRID_CELL_OF_HALF_LINK * half_link_distance(scenario)
    return min(MAX_GRID_N, max(DEFAULT_GRID_N, math.ceil(scenario.area / cell)))


def auto_assignment_n(scenario: Scenario, grid_n: int) -> int:
    """Assignment blocks per side: :data:`DEFAULT_ASSIGNMENT_N`, or the fewest whose block is
    at most :data:`BLOCK_OF_HALF_LINK` of the half-link distance where that is more; no more
    than the PDE's ``grid_n`` (a block is a group of its cells) nor
    :data:`MAX_ASSIGNMENT_N`."""
    block = BLOCK_OF_HALF_LINK * half_link_distance(scenario)
    wanted = max(DEFAULT_ASSIGNMENT_N, math.ceil(scenario.area / block))
    return min(grid_n, MAX_ASSIGNMENT_N, wanted)


def auto_class_n(grid_n: int) -> int:
    """Class cells per side: the PDE's own cells (``grid_n``, at most :data:`MAX_CLASS_N`).

    Why no coarser: a class's bin is one column of the slot's program holding ``count``
    sensors, so it enters or leaves the assignment as one, and the gains (the program's
    prices) jump by ``count`` times what one sensor's bin moves. At I = 300, J = 3,000 on the
    1 km field, 16 x 16 classes (~12 sensors each) left the Nash iteration at 0.5% of its
    first exploitability after 30 iterations (each best response moved the gains by their
    whole spatial range, 0.02 s of age, where the sensors one by one move them by a tenth of
    it); the PDE's 32 x 32 cells (~3 sensors each) reach 1e-3 of it in 8. Finer classes
    than the PDE's cells resolve nothing the UAV density can. On a large field the PDE's
    cells are at most 1/4 of the half-link distance (:func:`auto_grid_n`), so the classes
    resolve the radio range too."""
    return min(grid_n, MAX_CLASS_N)


@dataclass(frozen=True)
class SensorClasses:
    """The sensors of each class: ``members`` (J,) every sensor's class, ``counts`` (M,) the
    sensors per class, ``cells`` (M,) each class's cell of the n x n class grid (C order)."""

    n: int
    members: np.ndarray
    counts: np.ndarray
    cells: np.ndarray

    @property
    def num_classes(self) -> int:
        return len(self.counts)

    def membership(self) -> sp.csr_matrix:
        """(J, M) one per sensor in its class's column."""
        J = len(self.members)
        return sp.csr_matrix((np.ones(J), (np.arange(J), self.members)),
                             shape=(J, self.num_classes))


def make_classes(sensors: np.ndarray, length: float, n: int) -> SensorClasses:
    """The occupied cells of the n x n class grid on [0, length]^2, one class each."""
    idx = np.clip((np.asarray(sensors) / (length / n)).astype(np.int64), 0, n - 1)
    cell = idx[:, 0] * n + idx[:, 1]
    cells, members, counts = np.unique(cell, return_inverse=True, return_counts=True)
    return SensorClasses(n, members.astype(np.int64), counts.astype(float), cells)


def one_class_per_sensor(num_sensors: int) -> SensorClasses:
    """The per-sensor form written as classes: sensor j alone in class j."""
    return SensorClasses(0, np.arange(num_sensors), np.ones(num_sensors),
                         np.arange(num_sensors))


def class_links(scenario: Scenario, grid: Grid, sensors: np.ndarray,
                classes: SensorClasses) -> sp.csr_matrix:
    """(N, M) each class's mean link from every cell centre of ``grid``, sparse: the mean
    over its members of p_link(|x - y_j|), computed and stored only for the cells within the
    distance where p_link falls below :data:`NEGLIGIBLE_LINK` of its top (elsewhere 0, an
    error below 1e-12), so the cost and the memory are J times the cells within radio range,
    not J times the grid (at 31.6 km the dense links would need ~98 GiB)."""
    p_link = make_link_probability(scenario)
    reach = link_distance(scenario, NEGLIGIBLE_LINK)
    order = np.argsort(classes.members, kind="stable")
    bounds = np.searchsorted(classes.members[order], np.arange(classes.num_classes + 1))
    h, n = grid.h, grid.n
    rows, cols, vals = [], [], []
    for c in range(classes.num_classes):
        member = sensors[order[bounds[c]:bounds[c + 1]]]
        lo = np.clip(np.ceil((member.min(axis=0) - reach) / h - 0.5), 0, n - 1).astype(int)
        hi = np.clip(np.floor((member.max(axis=0) + reach) / h - 0.5), 0, n - 1).astype(int)
        ix, iy = np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1)
        cells = (ix[:, None] * n + iy[None, :]).ravel()
        d = np.linalg.norm(grid.points[cells][:, None, :] - member[None, :, :], axis=2)
        with np.errstate(under="ignore"):  # a link that underflows is a link that fails: 0
            p = p_link(d).mean(axis=1)
        keep = p > 0.0
        rows.append(cells[keep].astype(np.int32))
        cols.append(np.full(int(keep.sum()), c, dtype=np.int32))
        vals.append(p[keep])
    data = np.concatenate(vals)
    del vals  # (a region's links are 72 million: no copy kept longer than needed)
    row = np.concatenate(rows)
    del rows
    col = np.concatenate(cols)
    del cols
    P = sp.csr_matrix((data, (row, col)), shape=(grid.size, classes.num_classes))
    del data, row, col
    P.sort_indices()
    return P


def pick_form(form: str, num_sensors: int, class_n: int, rates: np.ndarray) -> str:
    """``sensors`` or ``classes``: the form asked for, or (``auto``) classes where the
    sensors outnumber the cells of the class grid (the classes are then fewer columns than
    the sensors) and share one sampling rate (members of a class must be exchangeable)."""
    uniform = bool(np.all(rates == rates[0])) if len(rates) else True
    if form == "classes" and not uniform:
        raise UserInputError("solver.sensor_form = 'classes' needs one sampling rate for all"
                             " sensors (sampling_rate_spread = 0): use 'sensors' or 'auto'")
    if form != "auto":
        return form
    return "classes" if uniform and num_sensors > class_n * class_n else "sensors"


@dataclass(frozen=True)
class SensorModel:
    """What a matching solve runs on: ``form`` (``sensors`` or ``classes``), the class grid's
    ``class_n`` (its setting, or the automatic one; unused by the per-sensor form), and
    ``in_range``: at most this many classes within a cell's reach (its links are stored for
    those only)."""

    form: str
    class_n: int
    in_range: int = 0

    def columns(self, num_sensors: int) -> int:
        """At most this many links per cell: the sensors, or the classes in range."""
        if self.form == "sensors":
            return num_sensors
        return min(num_sensors, self.class_n**2, self.in_range or self.class_n**2)


def classes_in_range(scenario: Scenario, class_n: int) -> int:
    """An upper bound on the class cells within the reach of one PDE cell (the disc of
    radius :data:`NEGLIGIBLE_LINK`'s distance, widened by the cells' diagonals)."""
    cell = scenario.area / class_n
    radius = link_distance(scenario, NEGLIGIBLE_LINK) / cell + 2.0
    return min(class_n**2, math.ceil(math.pi * radius**2))


def sensor_model(scenario: Scenario, form: str, class_n: int, grid_n: int) -> SensorModel:
    """The form and class grid of ``solver.sensor_form`` and ``solver.class_n`` (0: auto,
    :func:`auto_class_n`: the PDE's ``grid_n``)."""
    n = class_n or auto_class_n(grid_n)
    return SensorModel(pick_form(form, scenario.num_sensors, n,
                                 sensor_sampling_rates(scenario)), n,
                       classes_in_range(scenario, n))
