"""What a learner's network sees each slot: the paper's flat observation or the per-sensor one.

Below both the trainer (:mod:`rl.mfhppo`) and the guide (:mod:`rl.guide`), which reads the
same input to clone the equilibrium controller.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch

from rl.core import SwarmCore
from rl.sensor_obs import sensor_observation

if TYPE_CHECKING:
    from rl.indices import AssignmentWeight
    from rl.train_config import PPOConfig


def flat_observation(core: SwarmCore, link_obs: bool = False) -> np.ndarray:
    """(B, I, obs_dim) the paper's flat observation (:meth:`SwarmCore.observations`); with
    ``link_obs`` followed by p_link(d_ij) from each UAV to every sensor (J more features)."""
    obs = core.observations()
    if link_obs:
        diff = core.state.pos[:, :, None, :] - core.sensors[None, None, :, :]
        link = core.p_link(np.sqrt((diff * diff).sum(-1))).astype(np.float32)
        obs = np.concatenate([obs, link], axis=-1)
    return obs


def observe_candidates(core: SwarmCore, cfg: PPOConfig, weight: AssignmentWeight | None = None
                       ) -> tuple[torch.Tensor, np.ndarray | None]:
    """(network input as :func:`observe`, candidates (B, I, K) or None): with
    ``ppo.candidates = K`` the observation of each UAV's K candidates (rl/sensor_topk.py,
    whose assignment features use the linear weight), whose row k stands for sensor
    cand[b, i, k]; else every sensor's."""
    if not getattr(cfg, "candidates", 0):
        return observe(core, cfg, weight), None
    from rl.sensor_topk import topk_observation
    obs, cand = topk_observation(core, cfg.candidates)
    return torch.from_numpy(obs).permute(1, 0, 2).unsqueeze(0), cand


def chosen_sensors(choice: torch.Tensor, cand: np.ndarray | None) -> torch.Tensor:
    """(I, B) sensor indices of the (I, B) row choices: the candidates' (identity without)."""
    if cand is None:
        return choice
    return torch.from_numpy(np.take_along_axis(cand, choice.T.numpy()[..., None],
                                               axis=-1)[..., 0].T.copy())


def observe(core: SwarmCore, cfg: PPOConfig, weight: AssignmentWeight | None = None
            ) -> torch.Tensor:
    """(1, I, B, obs_dim): the network input of this slot as one time step, agent axis second
    (``weight``: the assignment features' weight, :func:`rl.sensor_obs.sensor_observation`)."""
    obs = (sensor_observation(core, weight=weight) if cfg.arch == "sensor"
           else flat_observation(core, cfg.link_obs))
    return torch.from_numpy(obs).permute(1, 0, 2).unsqueeze(0)
