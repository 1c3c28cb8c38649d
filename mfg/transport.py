"""The transport schemes of the FPK/HJB pair (``solver.transport``): one registry entry each.

An entry is the scheme's FPK step (:mod:`mfg.fpk_steps`), its adjoint HJB step
(:mod:`mfg.hjb_steps`) and what the rest of the solver needs to know about it, so that no
module matches a scheme's name: the time step (:func:`mfg.nash.time_step`), the densities the
costs act on (``Problem.acting``), whether the flows carry the population's velocity and the
HJB needs it (muscl), and whether the cooperative NLP can differentiate the step. Adding a
scheme is its two steps (in :mod:`mfg.fpk_steps` and :mod:`mfg.hjb_steps`), their two
three-line loaders here and one :class:`Transport` in :data:`TRANSPORTS`; ``solver.transport``'s
choices, the NLP's and the error messages follow from it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING

from mfg.runs.config import UserInputError

if TYPE_CHECKING:  # for the annotations only: both import numba or CasADi
    from mfg.grid import Grid
    from mfg.hamiltonian import CellHamiltonian


@dataclass(frozen=True)
class Transport:
    """One transport scheme: its two steps and the properties the solver branches on."""

    name: str
    # (grid, sigma, dt, v_max) -> solve(m0, vx, vy, check=True[, population]) -> m (T+1, n, n)
    fpk: Callable
    # (CellHamiltonian, grid, sigma, dt, v_max) -> step(u_next, factors) -> StepResult, with
    # step.factors(population, k): what of the population's flow the step needs (or None)
    hjb_step: Callable
    # the step solves M(v) m^{k+1} = m^k (backward Euler in transport): the form of the
    # cooperative NLP's constraint
    implicit: bool
    # step k's velocity and costs act on the post-step density m^{k+1} (as the simulator:
    # move, then poll) rather than on m^k
    acts_after_step: bool
    # the SolverConfig field bounding the automatic substeps' Courant number dt sqrt(2)
    # v_max / h (a bound the HJB's monotonicity also needs); None: stable for any dt, one step
    # per slot when automatic
    courant_setting: str | None
    # the step depends on the population (its flux factors): flows carry the velocity, the
    # HJB needs the population's flow, a mixture of populations is played as their mean
    # velocity
    population_dependent: bool
    # the cooperative NLP (CasADi/IPOPT) can differentiate the step
    nlp: bool

    @property
    def courant_bounded(self) -> bool:
        return self.courant_setting is not None


# The steps are imported when a solver first builds them, not with this module: the settings
# (solver.transport's choices) import the registry and every command reads the settings, while
# the steps load numba, CasADi and scipy.sparse, ten times the settings' import time
# (docs/performance.md, "(g)").
def implicit_fpk(grid: Grid, sigma: float, dt: float, v_max: float | None):
    """The implicit scheme's FPK (:mod:`mfg.fpk_steps`)."""
    from mfg.fpk_steps import implicit_fpk
    return implicit_fpk(grid, sigma, dt, v_max)


def implicit_hjb_step(cells: CellHamiltonian, grid: Grid, sigma: float, dt: float,
                      v_max: float):
    """The implicit scheme's backward HJB step (:mod:`mfg.hjb_steps`)."""
    from mfg.hjb_steps import ImplicitStep
    return ImplicitStep(cells, grid, sigma, dt, v_max)


def explicit_fpk(grid: Grid, sigma: float, dt: float, v_max: float | None):
    """The explicit scheme's FPK (:mod:`mfg.fpk_steps`)."""
    from mfg.fpk_steps import explicit_fpk
    return explicit_fpk(grid, sigma, dt, v_max)


def explicit_hjb_step(cells: CellHamiltonian, grid: Grid, sigma: float, dt: float,
                      v_max: float):
    """The explicit scheme's backward HJB step (:mod:`mfg.hjb_steps`)."""
    from mfg.hjb_steps import DonorCellStep
    return DonorCellStep(cells, grid, sigma, dt, v_max)


def muscl_fpk(grid: Grid, sigma: float, dt: float, v_max: float | None):
    """The muscl scheme's FPK (:mod:`mfg.fpk_steps`)."""
    from mfg.fpk_steps import muscl_fpk
    return muscl_fpk(grid, sigma, dt, v_max)


def muscl_hjb_step(cells: CellHamiltonian, grid: Grid, sigma: float, dt: float,
                   v_max: float):
    """The muscl scheme's backward HJB step (:mod:`mfg.hjb_steps`)."""
    from mfg.hjb_steps import MusclStep
    return MusclStep(cells, grid, sigma, dt, v_max)


TRANSPORTS = MappingProxyType({t.name: t for t in (
    Transport("implicit", implicit_fpk, implicit_hjb_step, implicit=True,
              acts_after_step=True, courant_setting=None, population_dependent=False, nlp=True),
    Transport("explicit", explicit_fpk, explicit_hjb_step, implicit=False,
              acts_after_step=False, courant_setting="courant", population_dependent=False,
              nlp=True),
    Transport("muscl", muscl_fpk, muscl_hjb_step, implicit=False, acts_after_step=False,
              courant_setting="muscl_courant", population_dependent=True, nlp=False),
)})
# the schemes the full cooperative NLP can differentiate (muscl's flux factors are not smooth)
NLP_TRANSPORTS = tuple(name for name, t in TRANSPORTS.items() if t.nlp)


def transport_scheme(name: str) -> Transport:
    """The registered scheme ``name``; a one-line error naming the allowed ones otherwise."""
    scheme = TRANSPORTS.get(name)
    if scheme is None:
        raise UserInputError(f"transport = {name!r} is not allowed: expected one of"
                             f" {', '.join(TRANSPORTS)}")
    return scheme
