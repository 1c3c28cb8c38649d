"""The equilibrium iterations of ``solve-mfg`` (``solver.method``): one registry entry each.

Every iteration is the same loop (:class:`mfg.nash.BestResponseIteration`: evaluate the flow,
compute the best response, move the population towards it); a method is how far it moves,
the weight of the new best response at outer iteration k (MFGLib's fictitious play, damped
fixed point, an adaptive one and one that backtracks). Adding a method is one
:class:`IterationMethod` in :data:`ITERATION_METHODS`; ``solver.method``'s choices follow.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from types import MappingProxyType
from typing import Protocol


class IterationProgress(Protocol):
    """What a weight rule reads of the iteration (:class:`mfg.nash.IterState`)."""

    k: int  # outer iterations done
    history: list[dict]  # one record per iteration, the current one already logged
    theta: float  # the adaptive iteration's current weight (its rule keeps it here)
    kept_exploitability: float | None  # a backtracking iteration's last kept point
    keep: bool  # a backtracking rule's verdict on the step just evaluated


class MethodSettings(Protocol):
    """What a weight rule reads of the settings (:class:`mfg.solver_config.SolverConfig`)."""

    damping: float


@dataclass(frozen=True)
class IterationMethod:
    name: str
    # (progress, settings) -> the weight in (0, 1] of the new best response
    weight: Callable[[IterationProgress, MethodSettings], float]
    # a step whose exploitability did not fall (the rule sets ``progress.keep`` false) is
    # undone: the iteration goes back to the last kept flow and steps from it by the weight
    backtracks: bool = False


def fictitious_weight(state: IterationProgress, settings: MethodSettings) -> float:
    """1/(k+1) on the new best response: the hovering start counts as the first of the
    averaged flows."""
    return 1.0 / (state.k + 2)


def damped_weight(state: IterationProgress, settings: MethodSettings) -> float:
    """The constant weight ``solver.damping``."""
    return settings.damping


ADAPTIVE_MIN_WEIGHT = 1.0 / 64.0


def adaptive_weight(state: IterationProgress, settings: MethodSettings) -> float:
    """Damped fixed point whose weight starts at 1 (the plain best-response iteration, the
    fastest when the coupling is weak, as here: the AoI couples the UAVs only through
    time-integrated ages) and is halved whenever the exploitability grows, which falls back
    to the damped iteration where full steps would oscillate."""
    h = state.history  # the current iteration's record is already logged
    if len(h) >= 2 and h[-1]["exploitability"] > h[-2]["exploitability"]:
        state.theta = max(0.5 * state.theta, ADAPTIVE_MIN_WEIGHT)
    return state.theta


BACKTRACK_DECREASE = 0.25  # a kept step removes at least this share of the exploitability


def backtracking_weight(state: IterationProgress, settings: MethodSettings) -> float:
    """A best-response iteration with backtracking on the exploitability: the step towards
    the best response is kept only if the exploitability falls by at least
    :data:`BACKTRACK_DECREASE` of the kept one (a sufficient decrease, as in Armijo's rule:
    on the matching model at n = 64 and 128 full steps near the end removed 5% and 17% of it
    for three and one iterations, where the half step from the same point converged); otherwise
    the iteration goes
    back to the last kept flow with half the weight, and after every kept step the weight
    doubles (at most 1). Made for the matching model (mfg/matching.py), whose best response
    is piecewise constant in the population (the program's prices are): near an equilibrium
    the best response stops changing, and the full step that the adaptive iteration gave up
    after its first growth lands on it, where a constant weight 1/2 only halves the distance
    per iteration. A trial that is not kept costs one evaluation."""
    e = state.history[-1]["exploitability"]
    kept = state.kept_exploitability
    # at the smallest weight a trial is kept even if it did not fall: the iteration moves
    state.keep = (kept is None or e < (1.0 - BACKTRACK_DECREASE) * kept
                  or state.theta <= ADAPTIVE_MIN_WEIGHT)
    if kept is not None:
        state.theta = (min(1.0, 2.0 * state.theta) if state.keep
                       else max(0.5 * state.theta, ADAPTIVE_MIN_WEIGHT))
    return state.theta


ITERATION_METHODS = MappingProxyType({m.name: m for m in (
    IterationMethod("fictitious", fictitious_weight),
    IterationMethod("damped", damped_weight),
    IterationMethod("adaptive", adaptive_weight),
    IterationMethod("backtracking", backtracking_weight, backtracks=True),
)})
