"""Settings of the mean-field solver (the ``[solver]`` table of a config file)."""

from __future__ import annotations

from dataclasses import dataclass

from mfg.iteration_methods import ITERATION_METHODS
from mfg.polling_models import DEFAULT_POLLING, POLLING_MODELS
from mfg.runs.config import UserInputError, Validated, setting
from mfg.sensor_classes import SENSOR_FORMS
from mfg.transport import NLP_TRANSPORTS
from mfg.transport import TRANSPORTS as TRANSPORT_SCHEMES

METHODS = tuple(ITERATION_METHODS)  # the registered equilibrium iterations
TRANSPORTS = tuple(TRANSPORT_SCHEMES)  # the registered FPK/HJB transport schemes
COOPERATIVE_METHODS = ("auto", "optimality", "nlp")
SOLVE_MODES = ("nash", "cooperative")  # what solve-mfg --mode solves (mfg.modes.solve)


@dataclass(frozen=True)
class SolverConfig(Validated):
    """Grid, time step, iteration and tolerance settings of ``solve-mfg``."""

    n: int = setting(0, "Grid cells per side (n x n finite volumes); 0 = automatic: 32, or"
                     " more where a cell of the field would exceed 1/4 of the distance at"
                     " which p_link falls to 1/2 (mfg/sensor_classes.py).", lo=0, hi=512)
    transport: str = setting("implicit", "Transport of the FPK/HJB pair: implicit donor cell"
                             " (backward Euler, any time step, steps per slot independent of"
                             " n), explicit donor cell (under the Courant bound, so the steps"
                             " grow with n) or muscl (second-order fluxes for a given velocity"
                             " field, explicit, under its Courant bound; see docs/mfg.md).",
                             choices=TRANSPORTS, source="docs/model.md §4; Achdou &"
                             " Capuzzo-Dolcetta 2010")
    substeps: int = setting(0, "PDE steps per slot; 0 = automatic: 1 for implicit transport,"
                            " the fewest meeting `courant` for explicit (which also refuses"
                            " fewer than its Courant bound needs on the grid).", lo=0,
                            hi=10000)
    courant: float = setting(0.9, "Explicit transport: the largest Courant number"
                             " dt*sqrt(2)*v_max/h the automatic substeps may reach.",
                             lo=0.0, lo_open=True, hi=1.0)
    muscl_courant: float = setting(0.5, "Muscl transport: the largest Courant number"
                                   " dt*sqrt(2)*v_max/h the automatic substeps may reach (at"
                                   " <= 0.5 the limiter is never cut back for positivity).",
                                   lo=0.0, lo_open=True, hi=1.0)
    method: str = setting("adaptive", "Equilibrium iteration: fictitious play (weight 1/(k+1)),"
                          " a damped fixed point (constant weight `damping`), or adaptive"
                          " (weight 1, halved when the exploitability grows), or backtracking"
                          " (a step is kept only if the exploitability falls; the weight"
                          " halves on a rejected step and doubles on a kept one: for"
                          " polling = 'matching').", choices=METHODS,
                          source="MFGLib; docs/model.md §4")
    damping: float = setting(0.5, "Weight of the new best response in the damped fixed point.",
                             lo=0.0, lo_open=True, hi=1.0)
    max_iter: int = setting(300, "Maximum outer iterations.", lo=1, hi=100000)
    rtol: float = setting(1e-3, "Stop when exploitability <= atol + rtol * the first one"
                          " (or, NOT converged, when it stalls: after 50 iterations, when its"
                          " best at its recent rate would not get there by max_iter).",
                          lo=0.0, hi=1.0, source="MFGLib")
    atol: float = setting(0.0, "Absolute exploitability tolerance (cost units: s of AoI).",
                          lo=0.0, hi=1e6)
    motion_cost: float = setting(1e-4, "epsilon, the motion cost (eps/2)|v|^2 per UAV.",
                                 lo=0.0, lo_open=True, hi=1e3, source="docs/model.md §4")
    polling: str = setting(DEFAULT_POLLING, "Polling model (mfg/polling_models.py):"
                           " proportional (a UAV at x polls sensor j with probability ~"
                           " (a_j p_link)^(1/polling_temperature), the paper's continuum rule)"
                           " or matching (each slot the transport program that assigns the UAV"
                           " mass to the sensors, one poll per sensor; a UAV's gain is its dual"
                           " potential; mfg/matching.py).",
                           choices=POLLING_MODELS, source="docs/model.md §4 and §4b")
    matching_classes: int = setting(16, "Matching: initial age classes per sensor (the"
                                    " initial ages U[0, A0_max] in this many quantile bins;"
                                    " 1 puts every sensor at its mean age; the share"
                                    " refreshed in each slot gets a bin of its own). A class"
                                    " flipping in or out of the assignment moves 1/R of a"
                                    " sensor's refresh: at 4 the coupling jumps enough that"
                                    " the n = 64 equilibrium iteration stalls at 3% of its"
                                    " first exploitability; 16 converges (docs/mfg.md).",
                                    lo=1, hi=64, source="docs/model.md §4b")
    matching_temperature: float = setting(0.0, "Matching: entropic smoothing tau of the"
                                          " assignment program, s of age (0: the exact program"
                                          " by the network simplex).", lo=0.0, hi=100.0,
                                          source="docs/model.md §4b")
    assignment_n: int = setting(0, "Matching: cells per side of the grid the assignment"
                                " program runs on (blocks of the PDE's cells; at most n);"
                                " 0 = automatic: 8, or more where a block of the field would"
                                " exceed 3/4 of the distance at which p_link falls to 1/2"
                                " (mfg/sensor_classes.py).", lo=0, hi=128,
                                source="ours (mfg/matching.py)")
    sensor_form: str = setting("auto", "Matching: the sensors one by one (sensors), as"
                               " classes of a class grid's cells, each a histogram weighted"
                               " by its sensor count (classes: cost independent of J), or"
                               " auto (classes where the sensors outnumber the class grid's"
                               " cells and share one sampling rate).", choices=SENSOR_FORMS,
                               source="ours (mfg/sensor_classes.py)")
    class_n: int = setting(0, "Matching, class form: class cells per side; 0 = automatic"
                           " (the PDE grid's n: coarser classes make the program's prices"
                           " jump and the equilibrium iteration stall).", lo=0, hi=4096,
                           source="ours (mfg/sensor_classes.py)")
    polling_temperature: float = setting(1.0, "tau of the continuum polling rule pi_j ~ (a_j"
                                         " p_link)^(1/tau): 1 is proportional, -> 0 max-weight.",
                                         lo=0.05, hi=100.0, source="docs/model.md §4")
    cooperative: str = setting("auto", "Cooperative solver: the optimality system (any grid),"
                               " the full CasADi/IPOPT NLP (coarse grids only), or auto (NLP"
                               " when n <= nlp_max_n, else the optimality system).",
                               choices=COOPERATIVE_METHODS, source="docs/model.md §4")
    nlp_max_n: int = setting(8, "Largest grid the full cooperative NLP accepts.", lo=4, hi=24)
    nlp_max_slots: int = setting(10, "Most slots the full cooperative NLP accepts.", lo=1,
                                 hi=100)
    jit: bool = setting(True, "Compile the CasADi Hamiltonian to C (falls back if no compiler).")

    def check(self) -> None:
        if self.assignment_n == 1:
            raise UserInputError("solver.assignment_n = 1 is out of range: allowed 0"
                                 " (automatic) or [2, 128]")
        if 0 < self.n < 4:
            raise UserInputError(f"solver.n = {self.n} is out of range: allowed 0 (automatic)"
                                 " or [4, 512]")
        if self.cooperative == "nlp" and self.transport not in NLP_TRANSPORTS:
            raise UserInputError(f"cooperative = 'nlp' needs a donor-cell transport"
                                 f" ({' or '.join(NLP_TRANSPORTS)}), got transport ="
                                 f" {self.transport!r}: use cooperative = 'optimality'")
        if self.cooperative == "nlp" and self.n > self.nlp_max_n:
            raise UserInputError(f"cooperative = 'nlp' needs n <= nlp_max_n = {self.nlp_max_n}"
                                 f" (got n = {self.n}): use cooperative = 'optimality'")
