"""MADQN, the paper's learned baseline (§VI-B): every UAV runs its own DQN (per-agent
networks, computed batched) that chooses which sensor to poll, while it flies the fixed circular
trajectories of :class:`rl.heuristics.CircularMotion`. Replay buffer, target network,
epsilon-greedy exploration decaying linearly over the first ``eps_fraction`` of the episodes,
Huber loss. The Q-network sees the UAV's own position, all AoIs and t/T (no mean field)."""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from mfg.scenario import Scenario
from rl.actor_critic import split_observation
from rl.core import SwarmCore
from rl.heuristics import CircularMotion
from rl.networks import AgentMLP
from rl.seeding import trainer_streams
from rl.train_config import DQNConfig


def build_qnet(scenario: Scenario, cfg: DQNConfig) -> AgentMLP:
    j = scenario.num_sensors
    return AgentMLP(scenario.num_uavs, 2 + j + 1, (cfg.hidden,) * cfg.layers, j, out_gain=1.0)


def local_obs(core: SwarmCore) -> torch.Tensor:
    """(I, B, 2 + J + 1) Q-network input."""
    obs = torch.from_numpy(core.observations()).permute(1, 0, 2)
    return split_observation(obs, core.num_sensors)[0]


@dataclass
class Replay:
    """Ring buffer of slots; every slot holds the transition of all I UAVs."""

    obs: torch.Tensor  # (N, I, D)
    action: torch.Tensor  # (N, I)
    reward: torch.Tensor  # (N,)
    next_obs: torch.Tensor  # (N, I, D)
    done: torch.Tensor  # (N,)
    size: int = 0
    pos: int = 0

    @classmethod
    def empty(cls, capacity: int, agents: int, dim: int) -> Replay:
        return cls(torch.zeros(capacity, agents, dim), torch.zeros(capacity, agents,
                                                                    dtype=torch.long),
                   torch.zeros(capacity), torch.zeros(capacity, agents, dim),
                   torch.zeros(capacity))

    def add(self, obs, action, reward, next_obs, done) -> None:
        """Add B slots: obs/next_obs (I, B, D), action (I, B), reward (B,), done bool."""
        n = reward.shape[0]
        idx = (self.pos + torch.arange(n)) % self.obs.shape[0]
        self.obs[idx] = obs.transpose(0, 1)
        self.action[idx] = action.T
        self.reward[idx] = reward
        self.next_obs[idx] = next_obs.transpose(0, 1)
        self.done[idx] = float(done)
        self.pos = int((self.pos + n) % self.obs.shape[0])
        self.size = min(self.size + n, self.obs.shape[0])

    def sample(self, n: int, gen: torch.Generator):
        i = torch.randint(0, self.size, (n,), generator=gen)
        return (self.obs[i].transpose(0, 1), self.action[i].T, self.reward[i],
                self.next_obs[i].transpose(0, 1), self.done[i])


class DQNTrainer:
    def __init__(self, scenario: Scenario, cfg: DQNConfig, seed: int, episodes: int) -> None:
        self.scenario, self.cfg, self.seed, self.total_episodes = scenario, cfg, seed, episodes
        # ---- seeding: one seed, independent streams for episodes, weights and exploration ----
        self.env_rng, self.gen = trainer_streams(seed, algo_tag=5)
        self.core = SwarmCore(scenario, cfg.num_envs)
        self.motion = CircularMotion(cfg.circle_radius_frac, cfg.circle_speed_frac)
        self.q = build_qnet(scenario, cfg)
        self.target = copy.deepcopy(self.q)
        self.opt = torch.optim.Adam(self.q.parameters(), lr=cfg.lr, eps=1e-5)
        dim = 2 + scenario.num_sensors + 1
        self.replay = Replay.empty(cfg.buffer_size, scenario.num_uavs, dim)
        self.episodes_done = self.iteration = self.grad_steps = self.slots = 0

    @property
    def episodes_per_iteration(self) -> int:
        return self.cfg.num_envs

    def epsilon(self) -> float:
        c = self.cfg
        frac = min(1.0, self.episodes_done / max(1.0, c.eps_fraction * self.total_episodes))
        return c.eps_start + frac * (c.eps_end - c.eps_start)

    def learn(self) -> float:
        c = self.cfg
        obs, action, reward, next_obs, done = self.replay.sample(c.batch_size, self.gen)
        with torch.no_grad():
            target = reward + c.gamma * (1.0 - done) * self.target(next_obs).max(-1).values
        q = self.q(obs).gather(-1, action.unsqueeze(-1)).squeeze(-1)  # (I, N)
        loss = F.smooth_l1_loss(q, target.expand_as(q), reduction="none").mean(1).sum()
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        # Per-agent gradient clipping: each UAV is its own learner.
        sq = sum(p.grad.reshape(p.shape[0], -1).pow(2).sum(1) for p in self.q.parameters())
        scale = torch.clamp(c.max_grad_norm / (sq.sqrt() + 1e-6), max=1.0)
        for p in self.q.parameters():
            p.grad.mul_(scale.view(-1, *([1] * (p.dim() - 1))))
        self.opt.step()
        self.grad_steps += 1
        if self.grad_steps % c.target_update == 0:
            self.target.load_state_dict(self.q.state_dict())
        return float(loss.detach()) / self.scenario.num_uavs

    def iterate(self) -> dict[str, Any]:
        t0 = time.perf_counter()
        c, core, sc = self.cfg, self.core, self.scenario
        eps = self.epsilon()
        core.reset(self.env_rng)
        self.motion.reset(core)
        obs = local_obs(core)
        costs, losses = [], []
        done = False
        while not done:
            with torch.no_grad():
                greedy = self.q(obs).argmax(-1)  # (I, B)
            explore = torch.rand(greedy.shape, generator=self.gen) < eps
            rand = torch.randint(0, sc.num_sensors, greedy.shape, generator=self.gen)
            action = torch.where(explore, rand, greedy)
            heading, speed = self.motion.velocity(core)
            res = core.step(heading, speed, action.T.numpy())
            done = res.done
            next_obs = local_obs(core)
            reward = torch.from_numpy(-res.cost / core.aoi_scale).float()
            self.replay.add(obs, action, reward, next_obs, done)
            obs = next_obs
            costs.append(res.cost)
            self.slots += 1
            if self.replay.size >= max(c.learning_starts, c.batch_size) and \
                    self.slots % c.train_every == 0:
                losses.append(self.learn())
        dt = time.perf_counter() - t0
        self.iteration += 1
        self.episodes_done += c.num_envs
        cost = np.stack(costs)
        return {"episode": self.episodes_done, "iteration": self.iteration,
                "avg_aoi": float(cost.mean()),
                "return": float((-cost / core.aoi_scale).sum(0).mean()),
                "q_loss": float(np.mean(losses)) if losses else float("nan"),
                "epsilon": eps, "grad_steps": self.grad_steps,
                "agent_steps_per_s": cost.size * sc.num_uavs / dt, "seconds": dt}

    def state_dict(self) -> dict[str, Any]:
        r = self.replay
        return {"q": self.q.state_dict(), "target": self.target.state_dict(),
                "opt": self.opt.state_dict(), "env_rng": self.env_rng.bit_generator.state,
                "gen": self.gen.get_state(), "torch_rng": torch.get_rng_state(),
                "replay": {k: getattr(r, k) for k in ("obs", "action", "reward", "next_obs",
                                                      "done", "size", "pos")},
                "counters": (self.episodes_done, self.iteration, self.grad_steps, self.slots)}

    def load_state_dict(self, s: dict[str, Any]) -> None:
        self.q.load_state_dict(s["q"])
        self.target.load_state_dict(s["target"])
        self.opt.load_state_dict(s["opt"])
        self.env_rng.bit_generator.state = s["env_rng"]
        self.gen.set_state(s["gen"])
        torch.set_rng_state(s["torch_rng"])
        self.replay = Replay(**s["replay"])
        self.episodes_done, self.iteration, self.grad_steps, self.slots = s["counters"]

    def policy(self, name: str = "madqn") -> Any:
        from rl.learned import DQNPolicy
        return DQNPolicy(self.q, self.motion, name)
