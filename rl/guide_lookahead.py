"""The matching equilibrium's controller with the lookahead motion as the guide's teacher
(``ppo.guide_teacher = mfg-lookahead``; the motion is :class:`rl.mfg_motion.Lookahead`).

The lookahead's velocity needs the simulator's state (the realised residual age of the
assigned sensor, the links from the candidate positions, the value u along the equilibrium's
path), which the observation holds only in part, so its targets are not read from the
observation as :class:`rl.guide.Guide`'s are: the trainer records the teacher's own action at
every state of the rollout (:meth:`LookaheadGuide.action_targets`, one teacher step per slot,
its assignment and lookahead on the learner's state) and the loss reads them back
(:meth:`LookaheadGuide.unpack`); the warm start records them on the teacher's episodes.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from rl.core import SwarmCore
from rl.guide import SPEED_FRACTION_RANGE, Guide, PolicyTargets


class LookaheadGuide(Guide):
    """:class:`rl.guide.Guide` whose teacher flies the lookahead motion (module doc)."""

    recorded = True

    def controller(self):
        """The matching equilibrium's controller, lookahead motion (value u included)."""
        from rl.mfg_policy import MFGPolicy

        return MFGPolicy(replace(self.sol, u=self.value), polling="matching",
                         motion="lookahead")

    def action_targets(self, core: SwarmCore, action=None) -> torch.Tensor:
        """(I, B, J + 3) the teacher's action at the core's state (``action``: already taken,
        (heading, speed, sensor) each (B, I)) as [one-hot of its sensor, logit of its speed
        fraction, its heading, the heading's weight |v| / v_max]."""
        if action is None:
            if not hasattr(self, "_teacher"):
                self._teacher = self.controller()
                self._teacher.reset(core, np.random.default_rng(0))  # its polls are no draw
            action = self._teacher.act(core)
        heading, speed, sensor = (np.asarray(a).T for a in action)  # (I, B)
        frac = np.minimum(speed, core.scenario.v_max) / core.scenario.v_max
        clipped = np.clip(frac, *SPEED_FRACTION_RANGE)
        onehot = np.eye(core.num_sensors)[sensor]
        rest = np.stack([np.log(clipped / (1 - clipped)), heading, frac], -1)
        return torch.from_numpy(np.concatenate([onehot, rest], -1)).float()

    def unpack(self, recorded: torch.Tensor) -> PolicyTargets:
        """The :class:`rl.guide.PolicyTargets` of recorded targets (..., J + 3)."""
        j = self.scenario.num_sensors
        return PolicyTargets(probs=recorded[..., :j], speed_u=recorded[..., j],
                             heading=recorded[..., j + 1], heading_weight=recorded[..., j + 2])
