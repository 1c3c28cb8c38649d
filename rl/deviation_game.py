"""The deviation game of an ε-Nash certificate: UAVs 1 … I − 1 fly a policy of the swarm (the
MFG controller, in ``mfaoi-compare certify``), UAV 0 deviates, and each episode scores the swarm's
average AoI and UAV 0's own running cost (docs/model.md §4). The run API plays it
(:func:`rl.run_api.run` with :class:`rl.run_api.DeviationGame`); the certificate's grid, gains
and page are :mod:`compare.certify`.

The deviations of UAV 0 (:data:`DEVIATIONS`): motion deviations keep the field's poll (UAV 0's
own draw under the proportional rule, its place in the swarm's assignment under the matching
one) and change the motion; polling deviations keep v* and change the poll: against the
proportional rule the max-weight sensor and the one discounted by the others' expected polls
(mfg-aware), against the matching rule the max-weight sensor and the best reply to the
population's assignment (mfg-reply). The learned best response is :mod:`rl.deviation_learner`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.evaluate import episode_rngs
from rl.heuristics import myopic_flight
from rl.indices import SEQUENTIAL_WEIGHT, make_weight
from rl.methods import make_heuristic
from rl.policy import Policy
from rl.sensor_obs import difference_reward

# The deviator's own random stream (a tag of the family of compare.certify.certificates's and
# rl.deviation_learner's)
DEVIATOR_TAG = 1501

Action = tuple[np.ndarray, np.ndarray, np.ndarray]  # heading, speed, sensor; (B,) each


class Deviation(Protocol):
    """UAV 0's controller while the others fly the MFG policy; ``act`` sees the MFG's action
    for the whole swarm this slot, (B, I) each, and returns UAV 0's (B,) each."""

    name: str

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Start of an episode batch, with UAV 0's own random stream."""

    def act(self, core: SwarmCore, field: Action) -> Action:
        """UAV 0's action for this slot, (B,) each."""


class FieldMotion:
    """Flies v* as the equilibrium does, polls by ``rule``: 'mfg' the MFG's own draw (no
    deviation: the gain is 0 exactly), 'max' the max-weight sensor argmax_j A_j p_0j, 'aware'
    the max-weight sensor discounted by the chance that one of the other UAVs delivers it,
    A_j p_0j Π_{k≥1} (1 − c π_kj p_kj) with π_kj ∝ A_j p_kj their polling rule (a deviation
    that knows how the equilibrium polls)."""

    def __init__(self, rule: str) -> None:
        self.rule, self.name = rule, {"mfg": "mfg", "max": "mfg-max", "aware": "mfg-aware"}[rule]

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Start of an episode batch."""
        pass

    def act(self, core: SwarmCore, field: Action) -> Action:
        """UAV 0's action for this slot, (B,) each."""
        heading, speed, sensor = (a[:, 0] for a in field)
        if self.rule == "mfg":
            return heading, speed, sensor
        link = core.p_link(core.distances())  # (B, I, J)
        age = core.state.aoi  # (B, J)
        # the score of the registry's weight for one UAV choosing alone (A_j p_0j: the
        # sequential heuristics' weight), not a formula of its own
        weight = make_weight(SEQUENTIAL_WEIGHT).pairs(core, link[:, 0], age)
        if self.rule == "aware" and core.num_uavs > 1:
            others = link[:, 1:] * age[:, None, :]
            pi = others / np.maximum(others.sum(-1, keepdims=True), 1e-300)
            hit = np.minimum(core.scenario.poll_capacity * pi * link[:, 1:], 1.0 - 1e-12)
            weight = weight * np.exp(np.log1p(-hit).sum(axis=1))
        return heading, speed, weight.argmax(axis=-1)


class FieldPolling:
    """A motion-only deviation: UAV 0 polls by the MFG's own draw (the polling rule the mean
    field fixes) but moves otherwise: 'hover' (speed 0) or 'myopic' (toward the drawn sensor at
    greedy's myopic best speed, :func:`rl.heuristics.myopic_flight`). In the MFG the control is
    the velocity only, so these are the deviations its Nash property speaks of."""

    def __init__(self, motion: str) -> None:
        self.motion, self.name = motion, motion

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Start of an episode batch."""
        pass

    def act(self, core: SwarmCore, field: Action) -> Action:
        """UAV 0's action for this slot, (B,) each."""
        heading, speed, sensor = (a[:, 0] for a in field)
        if self.motion == "hover":
            return heading, np.zeros_like(speed), sensor
        head, spd = myopic_flight(core, field[2])
        return head[:, 0], spd[:, 0], sensor


class HeuristicDeviation:
    """UAV 0 acts as the named heuristic would for it (computed for the whole swarm's state;
    UAV 0 comes first in greedy's sequential schedule, so it takes its own best sensor)."""

    def __init__(self, name: str) -> None:
        self.name, self.policy = name, make_heuristic(name)

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Start of an episode batch."""
        self.policy.reset(core, rng)

    def act(self, core: SwarmCore, field: Action) -> Action:
        """UAV 0's action for this slot, (B,) each."""
        return tuple(a[:, 0] for a in self.policy.act(core))


class PollsReply:
    """UAV 0 flies v* and polls its one-slot best reply to the other UAVs' polls this slot:
    argmax_j r_j p_0j Π_{k ≥ 1 polling j} (1 − c p_kj), the age it expects to remove alone
    (what its own cost counts), r the residual ages. Against the matching controller the
    others' polls are the population's assignment (deterministic given the state), so this is
    the matching model's polling deviation: a UAV that leaves the assignment for the sensor it
    gains most from, duplicates included. (Against the proportional rule the others' polls are
    random draws, and this reply knows them: an oracle deviation, stronger than mfg-aware.)"""

    name = "mfg-reply"

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Start of an episode batch."""
        pass

    def act(self, core: SwarmCore, field: Action) -> Action:
        """UAV 0's action for this slot, (B,) each."""
        heading, speed = field[0][:, 0], field[1][:, 0]
        return heading, speed, reply_sensor(core, field[2])


def reply_sensor(core: SwarmCore, polls: np.ndarray) -> np.ndarray:
    """(B,) UAV 0's best reply to ``polls`` (B, I), the others' sensors (class doc)."""
    link = core.p_link(core.distances())  # (B, I, J)
    batch, uavs, sensors = link.shape
    c = core.scenario.poll_capacity
    others = np.zeros((batch, uavs, sensors), dtype=bool)
    others[np.arange(batch)[:, None], np.arange(uavs)[None, :], polls] = True
    others[:, 0] = False
    miss = np.where(others, 1.0 - c * link, 1.0).prod(axis=1)  # (B, J): no other delivers
    return (core.residual_age() * link[:, 0] * miss).argmax(axis=-1)


# The deviations that assume the field polls by a rule (mfg-aware discounts by the others'
# π ∝ A p): refused against a field of a polling model whose rules do not include it. (The
# default deviations of each model are its entry's, mfg.polling_models.PollingModel.deviations.)
NEEDS_RULE = {"mfg-aware": "sample"}

DEVIATIONS = {
    "mfg": lambda: FieldMotion("mfg"),
    "hover": lambda: FieldPolling("hover"),
    "myopic": lambda: FieldPolling("myopic"),
    "mfg-max": lambda: FieldMotion("max"),
    "mfg-aware": lambda: FieldMotion("aware"),
    "mfg-reply": PollsReply,
    **{name: (lambda n=name: HeuristicDeviation(n))
       for name in ("greedy", "namas", "circular", "rstd", "matching")},
}
# The deviations that keep the MFG's polling rule and change the motion only (the MFG's game).
MOTION_ONLY = ("mfg", "hover", "myopic")


def with_deviation(field: Action, own: Action) -> Action:
    """The swarm's (B, I) action with UAV 0's replaced."""
    out = tuple(np.array(a, copy=True) for a in field)
    for whole, mine in zip(out, own, strict=True):
        whole[:, 0] = mine
    return out


def own_slot_cost(core: SwarmCore, removable: np.ndarray, speed0: np.ndarray,
                  sensor: np.ndarray, success: np.ndarray, motion_cost: float) -> np.ndarray:
    """(B,) UAV 0's running cost this slot: (ε/2)|v|² Δt − r_0 / J (module doc), s."""
    removed = difference_reward(removable, sensor, success, 1.0)[:, 0]
    v = np.clip(speed0, 0.0, core.scenario.v_max)
    return 0.5 * motion_cost * v * v * core.scenario.slot - removed / core.num_sensors


@dataclass
class DeviationResult:
    """Per-episode scores of one deviation (or of the undeviated swarm)."""

    name: str
    swarm: np.ndarray  # (K,) the swarm's average AoI, s
    own: np.ndarray  # (K,) UAV 0's own cost per slot, s
    costs: np.ndarray  # (T, K) the swarm's average AoI per slot, s
    clipped: np.ndarray  # (K,) actions whose speed was clipped


def play(field: Policy, deviation: Deviation | None, scenario: Scenario, episodes: int,
         seed: int, motion_cost: float, batch_size: int = 50,
         progress: Callable[[int], None] | None = None) -> DeviationResult:
    """UAVs 1 … I − 1 on ``field``, UAV 0 on ``deviation`` (None: the field's too), over
    ``episodes`` episodes of ``seed``, UAV 0 paying motion cost ``motion_cost``. The
    environment's and the field's random numbers are those of :func:`rl.evaluate.evaluate`
    for this seed whatever UAV 0 does (common random numbers: the gains are paired)."""
    env_rng, field_rng = episode_rngs(seed)
    own_rng = np.random.default_rng(np.random.SeedSequence([seed, DEVIATOR_TAG]))
    swarm, own, curves, clips = [], [], [], []
    left = episodes
    while left > 0:
        core = SwarmCore(scenario, min(batch_size, left))
        core.reset(env_rng)
        field.reset(core, field_rng)
        if deviation is not None:
            deviation.reset(core, own_rng)
        costs, mine = [], []
        clipped = np.zeros(core.batch_size, dtype=np.int64)
        done = False
        while not done:
            action = field.act(core)
            if deviation is not None:
                action = with_deviation(action, deviation.act(core, action))
            removable = core.residual_age()
            res = core.step(*action)
            costs.append(res.cost)
            clipped += res.clipped.sum(axis=1)
            mine.append(own_slot_cost(core, removable, action[1][:, 0], action[2],
                                      res.success, motion_cost))
            done = res.done
        swarm.append(np.mean(costs, axis=0))
        own.append(np.mean(mine, axis=0))
        curves.append(np.stack(costs))
        clips.append(clipped)
        left -= core.batch_size
        if progress is not None:
            progress(core.batch_size)
    return DeviationResult(getattr(deviation, "name", "mfg"), np.concatenate(swarm),
                           np.concatenate(own), np.concatenate(curves, axis=1),
                           np.concatenate(clips))
