"""The assignment weights (docs/model.md, "Assignment weights"): what a UAV's poll of a sensor is
worth this slot, the score every assignment rule maximises (``heuristics.matching_weight``).

Each weight scores (B, I, J) pairs from the core's state and the (B, I, J) link probabilities
p_ij. Ages are in seconds, A <- dt on a delivery, else A + dt, scored after the update (docs/
model.md §3); the literature's ages count slots with the same recurrence, so h = A / dt (less the
newest sample's age under Poisson sampling: the age a delivery removes, as for ``linear``):

- ``linear``: p (A - S), the expected age a poll removes this slot (the rule before the indices);
- ``maxweight``: p h (h + 2), Kadota et al.'s Max-Weight (IEEE/ACM ToN 2018): the expected
  drop of the quadratic Lyapunov function sum_j h_j^2 that one poll buys;
- ``whittle``: the Whittle index of the single-sensor problem, (p h / 2)(h + (2 - p) / p) in the
  infinite horizon at whole ages h, linear between them (:func:`whittle_index`). Near the
  horizon the exact index of the finite problem (:func:`finite_whittle_index`, the
  single-sensor DP with a subsidy) is k p h while the slots left k <= h + 1
  (:func:`last_slots_index`); ``whittle-horizon`` scores k p h there and the infinite-horizon
  index elsewhere.

Adding a weight is one entry in :data:`WEIGHTS`: an object with ``name``, ``reset(core)`` (at
each episode start, after ``core.reset``) and ``score(core, link)``, and the unit its scores are
divided by in the learners' features (about [-1, 1]; :func:`feature_unit`). The bound's own
index is meant to enter as one line, ``WeightEntry("relaxation", RelaxationIndex,
max_score_unit, unit_of_score=True)`` (``from rl.bound import RelaxationIndex``; its features'
unit is then the episode's largest score).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from rl.core import SwarmCore


class AssignmentWeight(Protocol):
    """The value of UAV i polling sensor j this slot, for every pair of B episodes."""

    name: str

    def reset(self, core: SwarmCore) -> None:
        """At episode start, after ``core.reset(rng)``."""

    def score(self, core: SwarmCore, link: np.ndarray) -> np.ndarray:
        """(B, I, J) scores from the (B, I, J) link probabilities ``link``."""


class LinearWeight:
    """p (A - S): the expected age (seconds) a poll removes this slot."""

    name = "linear"

    def reset(self, core: SwarmCore) -> None:
        """Stateless."""

    def score(self, core: SwarmCore, link: np.ndarray) -> np.ndarray:
        """(B, I, J) p_ij (A_j - S_j)."""
        return self.pairs(core, link, core.residual_age()[:, None, :])

    def pairs(self, core: SwarmCore, link: np.ndarray, age: np.ndarray) -> np.ndarray:
        """The score of pairs with links ``link`` and ages ``age`` (A - S, s), any shape."""
        return link * age


class MaxWeight:
    """Kadota's Max-Weight p h (h + 2), h in slots."""

    name = "maxweight"

    def reset(self, core: SwarmCore) -> None:
        """Stateless."""

    def score(self, core: SwarmCore, link: np.ndarray) -> np.ndarray:
        """(B, I, J) p_ij h_j (h_j + 2)."""
        return self.pairs(core, link, core.residual_age()[:, None, :])

    def pairs(self, core: SwarmCore, link: np.ndarray, age: np.ndarray) -> np.ndarray:
        """The score of pairs with links ``link`` and ages ``age`` (A - S, s), any shape."""
        h = age / core.scenario.slot
        return link * (h * (h + 2.0))


def whittle_index(h: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The infinite-horizon Whittle index of a sensor at age h (slots) polled with success
    probability p: (p h / 2)(h + (2 - p) / p) = p h (h - 1) / 2 + h at whole ages (docs/model.md
    derives it: the subsidy at which polling from age h on and from h + 1 on cost the same on
    average), linear between them (a sensor not yet refreshed in an episode keeps the fraction
    of its initial age; the DP's index there is that interpolation, n = floor(h):
    h + p n (n - 1) / 2 + p (h - n) n)."""
    n = np.floor(h)
    return h + p * n * (0.5 * (n - 1.0) + (h - n))


def last_slots_index(h: np.ndarray, p: np.ndarray, k: np.ndarray | int) -> np.ndarray:
    """k p h: the exact finite-horizon index with k slots left (this one included) while
    k <= h + 1, where at that price no later poll pays, so a delivery now saves h in each of
    the k slots."""
    return k * p * h


def finite_whittle_index(h: float, p: float, k: int, tol: float = 1e-10) -> float:
    """The exact Whittle index with k slots left (this one included) of one sensor at age h
    (slots), success probability p > 0: the subsidy C at which polling and not polling tie at
    (k, h) in the DP V_k(x) = min(x + 1 + V_{k-1}(x + 1), C + p (1 + V_{k-1}(1))
    + (1 - p)(x + 1 + V_{k-1}(x + 1))), V_0 = 0 (cost: the age after each slot). Bisection on
    C; the reference the closed forms are tested against (a scalar, for tests and docs)."""
    def gap(price: float) -> float:
        @cache
        def value(left: int, x: float) -> float:
            if left == 0:
                return 0.0
            wait = x + 1.0 + value(left - 1, x + 1.0)
            poll = price + p * (1.0 + value(left - 1, 1.0)) + (1.0 - p) * wait
            return min(wait, poll)
        return p * (h + value(k - 1, h + 1.0) - value(k - 1, 1.0)) - price

    lo, hi = 0.0, p * (h + k) * k + 1.0  # gap(lo) >= 0 >= gap(hi)
    while hi - lo > tol * (1.0 + hi):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if gap(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def capped_whittle(h: np.ndarray, p: np.ndarray, k: np.ndarray | int) -> np.ndarray:
    """The infinite-horizon index capped by k p h, the most any poll is worth with k slots
    left: a delivery lowers each of the k ages by at most h (the refreshed trajectory stays
    within h of the other under the same later polls), so every finite-horizon index is at
    most k p h. The cap makes the index vanish with p, as a link that never succeeds is worth
    nothing, where the closed form tends to h (and the sparse path, which drops such pairs,
    agrees with the dense assignment)."""
    return np.minimum(whittle_index(h, p), last_slots_index(h, p, k))


class WhittleWeight:
    """The infinite-horizon Whittle index at p = c_poll p_link, capped by k p h (k the slots
    left: :func:`capped_whittle`)."""

    name = "whittle"

    def reset(self, core: SwarmCore) -> None:
        """Stateless."""

    def score(self, core: SwarmCore, link: np.ndarray) -> np.ndarray:
        """(B, I, J) min((p h / 2)(h + (2 - p) / p), k p h)."""
        return self.pairs(core, link, core.residual_age()[:, None, :])

    def pairs(self, core: SwarmCore, link: np.ndarray, age: np.ndarray) -> np.ndarray:
        """The score of pairs with links ``link`` and ages ``age`` (A - S, s), any shape."""
        k = core.scenario.episode_slots - core.state.t
        return capped_whittle(age / core.scenario.slot, core.scenario.poll_capacity * link, k)


class HorizonWhittle:
    """The Whittle index with the slots left: k p h where that is exact (k <= h + 1), else the
    infinite-horizon index capped by k p h (:func:`capped_whittle`)."""

    name = "whittle-horizon"

    def reset(self, core: SwarmCore) -> None:
        """Stateless."""

    def score(self, core: SwarmCore, link: np.ndarray) -> np.ndarray:
        """(B, I, J) the index at k = T - t slots left."""
        return self.pairs(core, link, core.residual_age()[:, None, :])

    def pairs(self, core: SwarmCore, link: np.ndarray, age: np.ndarray) -> np.ndarray:
        """The score of pairs with links ``link`` and ages ``age`` (A - S, s), any shape."""
        p = core.scenario.poll_capacity * link
        h = age / core.scenario.slot
        k = core.scenario.episode_slots - core.state.t
        return np.where(k <= h + 1.0, last_slots_index(h, p, k), capped_whittle(h, p, k))


def age_unit(core: SwarmCore) -> float:
    """The largest age an episode can reach, seconds (``linear``'s unit)."""
    return core.aoi_scale


def slots_unit(core: SwarmCore) -> float:
    """h_max = the largest age in slots."""
    return core.aoi_scale / core.scenario.slot


def max_score_unit(score: np.ndarray) -> np.ndarray:
    """(B, 1, 1) each episode's largest score (at least 1e-12): the unit of a weight with no
    natural scale."""
    return np.maximum(score.max(axis=(1, 2), keepdims=True), 1e-12)


@dataclass(frozen=True)
class WeightEntry:
    """A registered weight: its name, how to build it, and its features' unit — a function of
    the core (a float), or of the score matrix itself (:func:`max_score_unit`)."""

    name: str
    build: Callable[[], AssignmentWeight]
    unit: Callable[..., float | np.ndarray]
    unit_of_score: bool = False


WEIGHTS: dict[str, WeightEntry] = {e.name: e for e in (
    WeightEntry("linear", LinearWeight, age_unit),
    WeightEntry("maxweight", MaxWeight, lambda core: slots_unit(core) * (slots_unit(core) + 2)),
    WeightEntry("whittle", WhittleWeight,
                lambda core: slots_unit(core) * (slots_unit(core) + 1) / 2),
    # k p h <= h min(T, h + 1) where it is used
    WeightEntry("whittle-horizon", HorizonWhittle, lambda core: slots_unit(core) * max(
        (slots_unit(core) + 1) / 2, min(core.scenario.episode_slots, slots_unit(core) + 1))),
)}


def _relaxation_index() -> AssignmentWeight:
    """The bound's own index (rl/relaxation_index.py), imported when first used: it solves
    the hover bound's duals of each episode at its start."""
    from rl.relaxation_index import RelaxationIndex

    return RelaxationIndex()


# The relaxation's index scores by each episode's own prices: its features' unit is the
# episode's largest score.
WEIGHTS["relaxation"] = WeightEntry("relaxation", _relaxation_index, max_score_unit,
                                    unit_of_score=True)
WEIGHT_NAMES = tuple(WEIGHTS)
DEFAULT_WEIGHT = "maxweight"  # the best on benchmarks/weight_suite.py (docs/model.md)
# greedy's and circular's sequential max-weight: the quadratic weights lose there at the
# paper's scale (greedy +1.33%, circular +1.80%: weight_suite.py --rule greedy|circular).
SEQUENTIAL_WEIGHT = "linear"
# What a policy.pt saved before the weights existed was trained with.
LEGACY_WEIGHT = "linear"


def pair_score(name: str, core: SwarmCore) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """The weight ``name`` as a score of gathered pairs, (link, A - S) -> score of any shape
    (the sparse assignment's candidate lists, rl/sparse_assignment.py): the weight's own
    ``pairs``. A weight with episode state over every pair (``relaxation``) has none: one line
    naming the ones that do."""
    weight = make_weight(name) if name in WEIGHTS else None
    if not hasattr(weight, "pairs"):
        from mfg.runs.config import UserInputError

        forms = [n for n, e in WEIGHTS.items() if hasattr(e.build, "pairs")]
        raise UserInputError(f"heuristics.matching_weight = {name!r} has no form on neighbour"
                             f" lists (large swarms): use one of {', '.join(forms)}")
    return lambda link, age: weight.pairs(core, link, age)


def make_weight(name: str) -> AssignmentWeight:
    """A fresh weight of that name (``ValueError`` naming the choices otherwise)."""
    if name not in WEIGHTS:
        raise ValueError(f"unknown assignment weight {name!r}: expected one of"
                         f" {', '.join(WEIGHT_NAMES)}")
    return WEIGHTS[name].build()


def feature_unit(weight: AssignmentWeight, core: SwarmCore, score: np.ndarray
                 ) -> float | np.ndarray:
    """What ``weight``'s scores are divided by in the learners' features, so that they lie in
    about [-1, 1] whatever the weight (a weight not in the registry: the episode's largest
    score)."""
    entry = WEIGHTS.get(weight.name)
    if entry is None or entry.unit_of_score:
        return max_score_unit(score)
    return entry.unit(core)
