"""Trained policies as :class:`rl.policy.Policy` objects, and loading them from a results
folder, so one evaluation function (and ``compare/``) runs them beside the heuristics."""

from __future__ import annotations

import numpy as np
import torch

from rl.actor_critic import ActorCritic
from rl.core import SwarmCore


class PPOPolicy:
    """MF-HPPO / PPO acting for every UAV of a SwarmCore batch; keeps the LSTM state between
    slots and resets it at each episode start."""

    def __init__(self, net: ActorCritic, v_max: float, deterministic: bool = True,
                 name: str = "mfhppo") -> None:
        self.net, self.v_max, self.deterministic, self.name = net, v_max, deterministic, name
        self._state = None
        self._gen = torch.Generator()

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        self._state = self.net.initial_state(core.batch_size)
        self._gen.manual_seed(int(rng.integers(0, 2**62)))

    @torch.no_grad()
    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        from rl.mfhppo import env_action, observe
        if self._state is None or self._state[0].shape[1] != core.batch_size:
            raise RuntimeError("call reset(core, rng) at the start of each episode")
        dist, _, self._state = self.net(observe(core), self._state)
        u, sensor = dist.mode() if self.deterministic else dist.sample(self._gen)
        return env_action(u[0], sensor[0], self.v_max)


class DQNPolicy:
    """MADQN acting greedily: the Q-networks choose sensors, the UAVs fly their circles."""

    def __init__(self, q, motion, name: str = "madqn") -> None:
        self.q, self.motion, self.name = q, motion, name

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        self.motion.reset(core)

    @torch.no_grad()
    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        from rl.madqn import local_obs
        sensor = self.q(local_obs(core)).argmax(-1).T.numpy()
        heading, speed = self.motion.velocity(core)
        return heading, speed, sensor
