"""The paper's literal MF-HPPO agent (paper Fig. 2; ``ppo.arch = "flat"``, ``--preset literal``;
the default is :mod:`rl.sensor_net`), all I agents in one module computed batched:
an LSTM state layer over the observation sequence, a continuous actor (mean of the diagonal
normal over heading and speed; state-independent log-std), a discrete actor (logits over the J
sensors) and a critic on the LSTM state concatenated with the mean field of the neighbours' last
actions (Yang et al. 2018).

Variants (one class, three switches): ``use_lstm=False`` feeds the observation straight to the
heads (MF-HPPO without LSTM); ``mean_field=False`` removes the mean field from the actors' input
and the critic (independent single-agent PPO); ``shared=True`` uses one set of weights for all
agents with a learned agent embedding appended to the observation.
"""

from __future__ import annotations

import torch
from torch import nn

from rl.distributions import HybridDistribution
from rl.networks import AgentLSTM, AgentMLP

State = tuple[torch.Tensor, torch.Tensor]


def split_observation(obs: torch.Tensor, num_sensors: int) -> tuple[torch.Tensor, torch.Tensor]:
    """SwarmCore observation [pos (2), AoI (J), mean field (3 + J), t/T (1)] ->
    (local part [pos, AoI, t/T] (2 + J + 1), mean field (3 + J))."""
    j = num_sensors
    local = torch.cat([obs[..., : 2 + j], obs[..., -1:]], dim=-1)
    return local, obs[..., 2 + j: 2 + j + 3 + j]


class ActorCritic(nn.Module):
    def __init__(self, num_agents: int, num_sensors: int, *, hidden: int = 256,
                 layers: int = 2, lstm_hidden: int = 256, use_lstm: bool = True,
                 mean_field: bool = True, shared: bool = False, embedding: int = 8,
                 init_log_std: float = 0.0, extra_obs: int = 0,
                 heading_log_std: float | None = None) -> None:
        super().__init__()
        self.num_agents, self.num_sensors = num_agents, num_sensors
        self.use_lstm, self.mean_field, self.shared = use_lstm, mean_field, shared
        self.extra_obs = extra_obs  # features appended after the SwarmCore observation
        mf_dim = 3 + num_sensors
        in_dim = 2 + num_sensors + 1 + (mf_dim if mean_field else 0) + extra_obs
        if shared:
            self.embedding = nn.Parameter(0.1 * torch.randn(num_agents, embedding))
            in_dim += embedding
        self.lstm = AgentLSTM(num_agents, in_dim, lstm_hidden, shared=shared) if use_lstm else None
        feat = lstm_hidden if use_lstm else in_dim
        hid = (hidden,) * layers
        # CleanRL init: sqrt(2) hidden, 0.01 policy outputs, 1.0 value output.
        self.actor_c = AgentMLP(num_agents, feat, hid, 2, shared=shared, out_gain=0.01)
        self.actor_d = AgentMLP(num_agents, feat, hid, num_sensors, shared=shared, out_gain=0.01)
        self.critic = AgentMLP(num_agents, feat + (mf_dim if mean_field else 0), hid, 1,
                               shared=shared, out_gain=1.0)
        start = torch.tensor([float(init_log_std if heading_log_std is None
                                    else heading_log_std), float(init_log_std)])
        self.log_std = nn.Parameter(start.expand(1 if shared else num_agents, 1, 2).clone())

    def initial_state(self, batch: int) -> State:
        """Zero LSTM state (h, c), each (I, batch, lstm_hidden); width 0 without the LSTM."""
        if self.lstm is None:
            z = torch.zeros(self.num_agents, batch, 0, dtype=self.log_std.dtype)
            return z, z
        return self.lstm.initial_state(batch)

    def forward(self, obs: torch.Tensor, state: State, starts: torch.Tensor | None = None,
                ) -> tuple[HybridDistribution, torch.Tensor, State]:
        """obs: (T, I, N, obs_dim) SwarmCore observations, agent axis second.

        Returns the hybrid distribution over (T, I, N), the values (T, I, N) and the state after
        the last step.
        """
        base = obs.shape[-1] - self.extra_obs
        local, mf = split_observation(obs[..., :base], self.num_sensors)
        if self.extra_obs:
            local = torch.cat([local, obs[..., base:]], dim=-1)
        x = torch.cat([local, mf], dim=-1) if self.mean_field else local
        steps, agents, batch, _ = x.shape
        if self.shared:
            emb = self.embedding[None, :, None, :].expand(steps, agents, batch, -1)
            x = torch.cat([x, emb], dim=-1)
        if self.lstm is not None:
            feat, state = self.lstm(x, state, starts)
        else:
            feat = x
        flat = feat.permute(1, 0, 2, 3).reshape(agents, steps * batch, -1)  # (I, T*N, F)
        mean = self.actor_c(flat)
        logits = self.actor_d(flat)
        critic_in = flat
        if self.mean_field:
            critic_in = torch.cat([flat, mf.permute(1, 0, 2, 3).reshape(agents, steps * batch, -1)],
                                  dim=-1)
        value = self.critic(critic_in)

        def back(t: torch.Tensor) -> torch.Tensor:  # (I, T*N, k) -> (T, I, N, k)
            return t.view(agents, steps, batch, -1).permute(1, 0, 2, 3)

        log_std = self.log_std.expand(agents, 1, 2)[None]  # (1, I, 1, 2)
        dist = HybridDistribution(back(mean), log_std, back(logits))
        return dist, back(value).squeeze(-1), state

def clip_grad_per_agent(model: ActorCritic, max_norm: float) -> torch.Tensor:
    """Clip each agent's gradient to norm ``max_norm`` separately (per-agent networks are
    separate learners: one agent's large gradient must not shrink the others'). With shared
    weights, the ordinary global clip. Returns the per-agent norms before clipping."""
    params = [p for p in model.parameters() if p.grad is not None]
    if model.shared:
        return torch.nn.utils.clip_grad_norm_(params, max_norm).reshape(1)
    return clip_grad_norm_per_agent(params, model.num_agents, max_norm)


def clip_grad_norm_per_agent(params: list[torch.Tensor], num_agents: int, max_norm: float
                             ) -> torch.Tensor:
    """Clip the gradients of per-agent parameters (leading axis = agent) to norm ``max_norm``
    for each agent separately; returns the (num_agents,) norms before clipping."""
    norms = torch.linalg.vector_norm(torch.stack(
        [torch.linalg.vector_norm(p.grad.reshape(num_agents, -1), dim=1) for p in params]),
        dim=0)
    scale = torch.clamp(max_norm / (norms + 1e-6), max=1.0)
    for p in params:
        p.grad.mul_(scale.view(-1, *([1] * (p.grad.dim() - 1))))
    return norms

