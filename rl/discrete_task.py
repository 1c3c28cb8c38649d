"""The discrete variant of the task: each UAV chooses only which sensor to poll, and its motion
follows a fixed, documented rule.

Why: trainers built for discrete (or continuous) actions — BenchMARL's MAPPO and IPPO among
them — cannot take our hybrid action (heading, speed, sensor). At the paper's scale motion buys
nothing measurable: the best heuristic (greedy max-weight) never moves, and replacing the
learned policies' motion by hovering changes their AoI by +0.001 ± 0.014 s (docs/rl.md,
"Motion is not learnt"). So the variant keeps the decision that matters and fixes the other.

Motion rules (:data:`MOTION_RULES`, one registry): ``hover`` = every UAV commands speed 0 (the
position noise of the model still moves it; heading is irrelevant at speed 0 and set to 0).

The same rule serves three places, so that they are one task:

- the PettingZoo environment, ``parallel_env(action="sensor")`` (a ``Discrete(J)`` action per
  UAV, :mod:`rl.env`);
- :class:`FixedMotionCore`, the batched simulator with the rule applied inside ``step``, on
  which our own learner trains (:func:`discrete_trainer`);
- :class:`FixedMotion`, a wrapper that gives any policy's sensor choices the rule's motion, with
  which every method is evaluated on the variant by :func:`rl.evaluate.evaluate`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from rl.core import StepResult, SwarmCore
from rl.guide_parts import AUTO_GUIDE, NO_GUIDE
from rl.indices import DEFAULT_WEIGHT
from rl.methods import Learner, learner

MotionRule = Callable[[SwarmCore, np.ndarray], tuple[np.ndarray, np.ndarray]]


def hover(core: SwarmCore, sensor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(heading, speed) = (0, 0) for every UAV: hover where it is."""
    zeros = np.zeros(np.shape(sensor), dtype=float)
    return zeros, zeros.copy()


MOTION_RULES: dict[str, MotionRule] = {"hover": hover}


def motion_rule(name: str) -> MotionRule:
    """The rule of that name (``ValueError`` naming the rules otherwise)."""
    if name not in MOTION_RULES:
        raise ValueError(f"motion = {name!r}: expected one of {tuple(MOTION_RULES)}")
    return MOTION_RULES[name]


class FixedMotionCore(SwarmCore):
    """The simulator of the discrete variant: ``step`` keeps the commanded sensors and replaces
    the commanded motion by the rule's (so a learner's continuous outputs have no effect)."""

    def __init__(self, scenario, batch_size: int = 1, sensors: np.ndarray | None = None,
                 motion: str = "hover") -> None:
        super().__init__(scenario, batch_size, sensors)
        self.motion_name, self._rule = motion, motion_rule(motion)

    def step(self, heading: np.ndarray, speed: np.ndarray, sensor: np.ndarray) -> StepResult:
        """One slot with the commanded sensors and the rule's motion."""
        rule_heading, rule_speed = self._rule(self, np.asarray(sensor))
        return super().step(rule_heading, rule_speed, sensor)


class FixedMotion:
    """Any policy's sensor choices with its motion replaced by the rule's (a ``Policy``)."""

    def __init__(self, policy, motion: str = "hover") -> None:
        self.policy, self._rule = policy, motion_rule(motion)
        self.name = getattr(policy, "name", type(policy).__name__)

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Start an episode of the wrapped policy."""
        self.policy.reset(core, rng)

    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The wrapped policy's sensors with the rule's heading and speed."""
        _, _, sensor = self.policy.act(core)
        heading, speed = self._rule(core, sensor)
        return heading, speed, sensor


def discrete_trainer(algo: str | Learner, scenario, cfg, episodes: int, motion: str = "hover",
                     matching_weight: str = DEFAULT_WEIGHT):
    """One of our learners (its registry entry, or its name, :mod:`rl.methods`) training on the
    discrete variant: its simulator is swapped for :class:`FixedMotionCore` before the first
    rollout, so every slot it trains on moves by the rule."""
    if getattr(cfg, "guide", None) == AUTO_GUIDE:  # the rule moves the UAVs: nothing to teach
        cfg = replace(cfg, guide=NO_GUIDE)
    trainer = learner(algo).make_trainer(scenario, cfg, episodes, matching_weight)
    old = trainer.core
    trainer.core = FixedMotionCore(old.scenario, old.batch_size, old.sensors, motion)
    return trainer
