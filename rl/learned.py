"""Trained policies as :class:`rl.policy.Policy` objects, and loading them from a results
folder, so one evaluation function (and ``compare/``) runs them beside the heuristics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from rl.core import SwarmCore


class PPOPolicy:
    """MF-HPPO / PPO acting for every UAV of a SwarmCore batch (:func:`rl.mfhppo.act`, the
    trainer's own decision step); keeps the LSTM state between slots and resets it at each
    episode start."""

    def __init__(self, net: torch.nn.Module, cfg, deterministic: bool = True,
                 name: str = "mfhppo") -> None:
        self.net, self.cfg, self.deterministic, self.name = net, cfg, deterministic, name
        self._state = None
        self._gen = torch.Generator()

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        self._state = self.net.initial_state(core.batch_size)
        self._gen.manual_seed(int(rng.integers(0, 2**62)))

    @torch.no_grad()
    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        from rl.mfhppo import act
        if self._state is None or self._state[0].shape[1] != core.batch_size:
            raise RuntimeError("call reset(core, rng) at the start of each episode")
        step = act(self.net, core, self.cfg, self._state, self._gen, self.deterministic)
        self._state = step["state"]
        return step["action"]


class DQNPolicy:
    """MADQN acting greedily: the Q-network (sensor-centric shared or per-agent flat, see
    :mod:`rl.madqn`) chooses each UAV's sensor, the UAVs fly their circles."""

    def __init__(self, q, motion, name: str = "madqn") -> None:
        self.q, self.motion, self.name = q, motion, name

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        self.motion.reset(core)

    @torch.no_grad()
    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        from rl.madqn import observe
        sensor = self.q(observe(core, self.q)).argmax(-1).T.numpy()
        heading, speed = self.motion.velocity(core)
        return heading, speed, sensor


def load_policy(folder: str | Path, deterministic: bool | None = None):
    """(policy, scenario) of a finished ``train-rl`` learner run, from its ``policy.pt``.

    ``deterministic`` overrides the PPO config's ``deterministic_eval`` when given."""
    from mfg.runs.config import UserInputError, from_mapping
    from mfg.system.scenario import Scenario
    from rl.checkpoint import load_checkpoint
    from rl.train_config import DQNConfig, PPOConfig

    path = Path(folder) / "policy.pt"
    if not path.is_file():
        raise UserInputError(f"{str(folder)!r} holds no trained policy (policy.pt)")
    saved = load_checkpoint(path, ("algo", "scenario", "config", "weights"))
    scenario = from_mapping(Scenario, saved["scenario"])
    algo = saved["algo"]
    if algo == "madqn":
        from rl.heuristics import CircularMotion
        from rl.madqn import build_qnet
        config = dict(saved["config"])
        if "arch" not in config:  # saved before the sensor-centric MADQN: the paper's design
            config.update(arch="flat", reward="team", double=False)
        cfg = from_mapping(DQNConfig, config)
        q = build_qnet(scenario, cfg)
        q.load_state_dict(saved["weights"])
        motion = CircularMotion(cfg.circle_radius_frac, cfg.circle_speed_frac)
        return DQNPolicy(q, motion, algo), scenario
    from rl.mfhppo import build_network
    cfg = from_mapping(PPOConfig, saved["config"])
    net = build_network(scenario, cfg)
    net.load_state_dict(saved["weights"])
    det = cfg.deterministic_eval if deterministic is None else deterministic
    return PPOPolicy(net, cfg, det, algo), scenario
