"""MADQN, the paper's learned baseline (§VI-B): every UAV runs a DQN that chooses which sensor
to poll, while it flies the fixed circular trajectories of :class:`rl.heuristics.CircularMotion`.
Replay buffer, target network, epsilon-greedy exploration decaying linearly over the first
``eps_fraction`` of the episodes, Huber loss, optionally double DQN.

Two architectures (``DQNConfig.arch``):

- ``sensor`` (default, issue 10): :class:`SensorQNet`, one network shared by every UAV over the
  sensor-centric observation of :mod:`rl.sensor_obs`. A shared per-sensor encoder, mean/max
  pooling joined with the context into a UAV state z_i, and a sensor-scoring head
  Q_ij = V(z_i) + w · relu(U [e_ij, x_ij] + W z_i + b): one set of weights across sensors and
  UAVs, so Q is permutation-equivariant over the sensors and J can change without retraining.
- ``flat`` (the paper-literal ablation): per-agent Q-networks (computed batched) over the UAV's
  own position, all AoIs and t/T (no mean field), with J unrelated outputs.

Rewards (``DQNConfig.reward``): ``difference`` gives each UAV the exact one-slot counterfactual
of the team cost (:func:`rl.sensor_obs.difference_reward`), ``team`` gives every UAV -c(t).

The replay buffer stores observations as float16, each once (the sensor observation at the
paper's scale is 20 UAVs x 1309 floats per slot; a slot's next observation is the one stored B
slots later), and per-UAV rewards (N, I).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from mfg.system.scenario import Scenario
from rl.actor_critic import clip_grad_norm_per_agent, split_observation
from rl.core import SwarmCore
from rl.dqn_config import DQNConfig
from rl.heuristics import CircularMotion
from rl.indices import DEFAULT_WEIGHT, LEGACY_WEIGHT, AssignmentWeight, make_weight
from rl.networks import AgentMLP
from rl.seeding import trainer_streams
from rl.sensor_net import SensorScoringHead, orthogonal_linear, pool
from rl.sensor_obs import (
    CONTEXT_FEATURES,
    SENSOR_FEATURES,
    difference_reward,
    obs_size,
    sensor_observation,
    split_sensor_observation,
)

STORE_DTYPE = torch.float16  # replay observations (every feature is scaled to about [-1, 1])


class SensorQNet(nn.Module):
    """Q_ij for every UAV i and sensor j from the flat sensor-centric observation (module doc).

    Input (..., J F + C), output (..., J); the leading axes (UAVs, batch) are free: one set of
    weights for every UAV and sensor, and J is read from the input's width (``num_sensors`` is
    the training scenario's, kept for reference)."""

    def __init__(self, num_sensors: int, *, encoder: int = 32, hidden: int = 64,
                 layers: int = 1) -> None:
        super().__init__()
        n_feat, n_ctx = len(SENSOR_FEATURES), len(CONTEXT_FEATURES)
        self.num_sensors = num_sensors
        self.encode = nn.Sequential(orthogonal_linear(n_feat, encoder), nn.ReLU(),
                                    orthogonal_linear(encoder, encoder), nn.ReLU())
        trunk: list[nn.Module] = []
        for k in range(layers):
            trunk += [orthogonal_linear(2 * encoder + n_ctx if k == 0 else hidden, hidden),
                      nn.ReLU()]
        self.trunk = nn.Sequential(*trunk)
        self.score = SensorScoringHead(encoder + n_feat, hidden, encoder, out_gain=1.0)
        self.value = orthogonal_linear(hidden, 1, gain=1.0)

    def forward(self, obs: torch.Tensor, at: torch.Tensor | None = None) -> torch.Tensor:
        """Q values (..., J) of every sensor from the flat sensor-centric observation (..., J F +
        C); with ``at`` (...) sensor indices, only Q at those sensors (...).

        The encoder runs on every sensor either way (the pooling needs them all), but the
        scoring head, which is per (UAV, sensor) pair like the encoder, then runs on one pair
        per UAV: a gradient step needs Q at the taken sensor, and double DQN's target
        network at the online network's pick, so this takes the head's forward and backward
        over all J pairs out of two of a step's three passes (the same values to float
        rounding; tested)."""
        rows, ctx = split_sensor_observation(obs)  # any J: the weights are per sensor
        enc = self.encode(rows)  # (..., J, E)
        z = self.trunk(torch.cat([pool(enc), ctx], dim=-1))
        if at is None:
            return self.score((enc, rows), z) + self.value(z)
        idx = at[..., None, None]
        parts = tuple(x.gather(-2, idx.expand(*at.shape, 1, x.shape[-1])) for x in (enc, rows))
        return (self.score(parts, z) + self.value(z)).squeeze(-1)


def q_at(q: nn.Module, obs: torch.Tensor, sensor: torch.Tensor) -> torch.Tensor:
    """Q of each UAV's ``sensor`` (...) under the network ``q`` from observations (..., D):
    :class:`SensorQNet` scores that sensor only, the flat networks score all and pick."""
    if isinstance(q, SensorQNet):
        return q(obs, at=sensor)
    return q(obs).gather(-1, sensor.unsqueeze(-1)).squeeze(-1)


def build_qnet(scenario: Scenario, cfg: DQNConfig) -> nn.Module:
    """The Q-network ``cfg.arch`` names: :class:`SensorQNet`, or per-agent MLPs over the flat
    observation."""
    j = scenario.num_sensors
    if cfg.arch == "sensor":
        return SensorQNet(j, encoder=cfg.encoder, hidden=cfg.hidden, layers=cfg.layers)
    return AgentMLP(scenario.num_uavs, 2 + j + 1, (cfg.hidden,) * cfg.layers, j, out_gain=1.0)


def obs_dim(scenario: Scenario, cfg: DQNConfig) -> int:
    """Width D of one UAV's Q-network input for this scenario and architecture."""
    j = scenario.num_sensors
    return obs_size(j) if cfg.arch == "sensor" else 2 + j + 1


def local_obs(core: SwarmCore) -> torch.Tensor:
    """(I, B, 2 + J + 1) flat Q-network input."""
    obs = torch.from_numpy(core.observations()).permute(1, 0, 2)
    return split_observation(obs, core.num_sensors)[0]


def observe(core: SwarmCore, q: nn.Module, weight: AssignmentWeight | None = None
            ) -> torch.Tensor:
    """(I, B, D) input of the Q-network ``q``: sensor-centric for :class:`SensorQNet` (its
    assignment features scored by ``weight``, default :data:`rl.indices.DEFAULT_WEIGHT`)."""
    if isinstance(q, SensorQNet):
        return torch.from_numpy(sensor_observation(core, weight=weight)).transpose(0, 1)
    return local_obs(core)


@dataclass
class Replay:
    """Ring buffer of slots; every slot holds the transition of all I UAVs.

    Each observation is stored once: the next observation of a slot is the observation of the
    slot ``block`` (B, the parallel episodes) places later, which the next :meth:`add` writes
    (the episodes are stepped together, so slot t + 1 of episode b follows slot t of b by B
    places); until then it waits in ``pending``. At an episode's last slot that place holds the
    next episode's first observation instead, which ``done`` multiplies by 0 in every target.
    This halves the replay's memory (1 GB instead of 2 at I = 20, J = 400)."""

    obs: torch.Tensor  # (N, I, D) float16
    action: torch.Tensor  # (N, I)
    reward: torch.Tensor  # (N, I)
    done: torch.Tensor  # (N,)
    pending: torch.Tensor  # (B, I, D) float16: the next observations of the last B slots
    size: int = 0
    pos: int = 0

    @classmethod
    def empty(cls, capacity: int, agents: int, dim: int, block: int) -> Replay:
        """An empty ring buffer of ``capacity`` slots for ``agents`` UAVs, observations of width
        ``dim`` and ``block`` episodes stepped together."""
        if capacity < block:
            raise ValueError(f"replay: capacity {capacity} below the {block} parallel episodes")
        return cls(torch.zeros(capacity, agents, dim, dtype=STORE_DTYPE),
                   torch.zeros(capacity, agents, dtype=torch.long),
                   torch.zeros(capacity, agents),
                   torch.zeros(capacity),
                   torch.zeros(block, agents, dim, dtype=STORE_DTYPE))

    @property
    def block(self) -> int:
        """Slots added per :meth:`add` (the parallel episodes)."""
        return self.pending.shape[0]

    def add(self, obs, action, reward, next_obs, done) -> None:
        """Add B slots: obs/next_obs (I, B, D), action (I, B), reward (I, B), done bool."""
        n = reward.shape[1]
        if n != self.block:
            raise ValueError(f"replay: {n} slots added, expected the {self.block} episodes")
        idx = (self.pos + torch.arange(n)) % self.obs.shape[0]
        self.obs[idx] = obs.transpose(0, 1).to(STORE_DTYPE)
        self.action[idx] = action.T
        self.reward[idx] = reward.T
        self.pending[:] = next_obs.transpose(0, 1).to(STORE_DTYPE)
        self.done[idx] = float(done)
        self.pos = int((self.pos + n) % self.obs.shape[0])
        self.size = min(self.size + n, self.obs.shape[0])

    def sample(self, n: int, gen: torch.Generator):
        """(obs (I, n, D), action (I, n), reward (I, n), next_obs, done (n,)); the observations
        in the storage dtype (float16: the learner converts one group of UAVs at a time)."""
        cap = self.obs.shape[0]
        i = torch.randint(0, self.size, (n,), generator=gen)
        # places since the newest block began: < B means the successor is still pending
        age = (self.pos - 1 - i) % cap
        last = age < self.block
        nxt = self.obs[(i + self.block) % cap]
        if bool(last.any()):
            nxt[last] = self.pending[self.block - 1 - age[last]]
        return (self.obs[i].transpose(0, 1), self.action[i].T, self.reward[i].T,
                nxt.transpose(0, 1), self.done[i])


class DQNTrainer:
    def __init__(self, scenario: Scenario, cfg: DQNConfig, seed: int, episodes: int,
                 matching_weight: str = DEFAULT_WEIGHT) -> None:
        self.scenario, self.cfg, self.seed, self.total_episodes = scenario, cfg, seed, episodes
        self.matching_weight = matching_weight  # of the assignment features (stateless ones)
        # ---- seeding: one seed, independent streams for episodes, weights and exploration ----
        self.env_rng, self.gen = trainer_streams(seed, algo_tag=5)
        self.core = SwarmCore(scenario, cfg.num_envs)
        self.motion = CircularMotion(cfg.circle_radius_frac, cfg.circle_speed_frac)
        self.q = build_qnet(scenario, cfg)
        self.target = copy.deepcopy(self.q)
        self.opt = torch.optim.Adam(self.q.parameters(), lr=cfg.lr, eps=1e-5)
        self.replay = Replay.empty(cfg.buffer_size, scenario.num_uavs, obs_dim(scenario, cfg),
                                   cfg.num_envs)
        self.episodes_done = self.iteration = self.grad_steps = self.slots = 0

    @property
    def episodes_per_iteration(self) -> int:
        """Episodes simulated per :meth:`iterate` (``num_envs``)."""
        return self.cfg.num_envs

    def epsilon(self) -> float:
        """This iteration's exploration rate: linear from eps_start to eps_end over the first
        eps_fraction of the episodes."""
        c = self.cfg
        frac = min(1.0, self.episodes_done / max(1.0, c.eps_fraction * self.total_episodes))
        return c.eps_start + frac * (c.eps_end - c.eps_start)

    def learn(self) -> float:
        """One gradient step on a replay minibatch (Huber loss, optionally double DQN, gradient
        clipping); updates the target network every target_update steps; returns the loss per
        UAV."""
        c = self.cfg
        obs, action, reward, next_obs, done = self.replay.sample(c.batch_size, self.gen)
        self.opt.zero_grad(set_to_none=True)
        total = 0.0
        for agents in self._agent_chunks(obs.shape):
            # the loss is a sum over UAVs: each group's part, its gradient added
            total += self._chunk_loss(obs[agents], action[agents], reward[agents],
                                      next_obs[agents], done)
        if isinstance(self.q, SensorQNet):  # one learner shared by every UAV
            nn.utils.clip_grad_norm_(self.q.parameters(), c.max_grad_norm)
        else:  # per-agent gradient clipping: each UAV is its own learner
            clip_grad_norm_per_agent(list(self.q.parameters()), self.scenario.num_uavs,
                                     c.max_grad_norm)
        self.opt.step()
        self.grad_steps += 1
        if self.grad_steps % c.target_update == 0:
            self.target.load_state_dict(self.q.state_dict())
        return total / self.scenario.num_uavs

    def _agent_chunks(self, shape: torch.Size) -> list[slice]:
        """Groups of UAVs of at most ``cfg.update_pairs`` (UAV, sensor) pairs per pass of the
        shared Q-network (the per-agent flat networks take every UAV at once): the per-pair
        activations stay small at large J, so a step's cost grows with the pairs (the
        gradient is the same up to float rounding)."""
        agents, batch = shape[:2]
        if not isinstance(self.q, SensorQNet):
            return [slice(0, agents)]
        size = max(1, min(agents, self.cfg.update_pairs // max(batch * self.scenario.num_sensors,
                                                               1)))
        return [slice(a, min(a + size, agents)) for a in range(0, agents, size)]

    def _chunk_loss(self, obs: torch.Tensor, action: torch.Tensor, reward: torch.Tensor,
                    next_obs: torch.Tensor, done: torch.Tensor) -> float:
        """Backpropagate these UAVs' summed Huber loss (gradients accumulate); returns it."""
        c = self.cfg
        obs, next_obs = obs.float(), next_obs.float()
        with torch.no_grad():
            if c.double:  # the target network values the online network's pick only
                next_v = q_at(self.target, next_obs, self.q(next_obs).argmax(-1))
            else:
                next_v = self.target(next_obs).max(-1).values
            target = reward + c.gamma * (1.0 - done) * next_v  # (I', N)
        q = q_at(self.q, obs, action)  # (I', N)
        loss = F.smooth_l1_loss(q, target, reduction="none").mean(1).sum()
        loss.backward()
        return float(loss.detach())

    def finish(self) -> None:
        """No last step: the trained network is the policy (rl.policy.Trainer)."""
        return None

    def iterate(self) -> dict[str, Any]:
        """One batch of ``num_envs`` episodes with epsilon-greedy sensors, storing every slot and
        learning every train_every slots; returns the iteration's metrics row."""
        t0 = time.perf_counter()
        c, core, sc = self.cfg, self.core, self.scenario
        eps = self.epsilon()
        core.reset(self.env_rng)
        self.motion.reset(core)
        obs = observe(core, self.q)
        costs, losses = [], []
        done = False
        while not done:
            with torch.no_grad():
                greedy = self.q(obs).argmax(-1)  # (I, B)
            explore = torch.rand(greedy.shape, generator=self.gen) < eps
            rand = torch.randint(0, sc.num_sensors, greedy.shape, generator=self.gen)
            action = torch.where(explore, rand, greedy)
            heading, speed = self.motion.velocity(core)
            removable = core.residual_age()  # what a delivery removes, before the slot
            sensor = action.T.numpy()
            res = core.step(heading, speed, sensor)
            done = res.done
            next_obs = observe(core, self.q)
            if c.reward == "difference":
                reward = difference_reward(removable, sensor, res.success, core.aoi_scale).T
            else:
                reward = np.broadcast_to(-res.cost / core.aoi_scale, action.shape)
            self.replay.add(obs, action, torch.from_numpy(np.ascontiguousarray(reward)).float(),
                            next_obs, done)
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
                # None (an empty cell in metrics.csv) before the first gradient step: no loss
                "q_loss": float(np.mean(losses)) if losses else None,
                "epsilon": eps, "grad_steps": self.grad_steps,
                "agent_steps_per_s": cost.size * sc.num_uavs / dt, "seconds": dt}

    def state_dict(self) -> dict[str, Any]:
        """Plain data only (tensors, ints, floats, dicts): loadable with weights_only=True."""
        r = self.replay
        return {"q": self.q.state_dict(), "target": self.target.state_dict(),
                "opt": self.opt.state_dict(), "env_rng": self.env_rng.bit_generator.state,
                "gen": self.gen.get_state(), "torch_rng": torch.get_rng_state(),
                "replay": {k: getattr(r, k) for k in ("obs", "action", "reward", "done",
                                                      "pending", "size", "pos")},
                "counters": [self.episodes_done, self.iteration, self.grad_steps, self.slots]}

    def load_state_dict(self, s: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict` (networks, optimiser, generators, replay, counters) to
        resume a run."""
        self.q.load_state_dict(s["q"])
        self.target.load_state_dict(s["target"])
        self.opt.load_state_dict(s["opt"])
        self.env_rng.bit_generator.state = s["env_rng"]
        self.gen.set_state(s["gen"])
        torch.set_rng_state(s["torch_rng"])
        self.replay = Replay(**s["replay"])
        self.episodes_done, self.iteration, self.grad_steps, self.slots = (
            int(v) for v in s["counters"])

    def weights(self) -> dict[str, Any]:
        """The online Q-network's weights (what ``policy.pt`` stores)."""
        return self.q.state_dict()

    def policy(self, name: str = "madqn") -> DQNPolicy:
        """The greedy policy of the current Q-network."""
        return DQNPolicy(self.q, self.motion, name, self.matching_weight)


class DQNPolicy:
    """MADQN acting greedily: the Q-network (sensor-centric shared or per-agent flat, see the
    module doc) chooses each UAV's sensor, the UAVs fly their circles."""

    def __init__(self, q: nn.Module, motion: CircularMotion, name: str = "madqn",
                 matching_weight: str = DEFAULT_WEIGHT) -> None:
        self.q, self.motion, self.name = q, motion, name
        self.weight = make_weight(matching_weight)  # what its features were trained with

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Place the circles for this episode's swarm."""
        self.motion.reset(core)
        self.weight.reset(core)

    @torch.no_grad()
    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each UAV's greedy sensor from the Q-network; the motion flies the circles."""
        sensor = self.q(observe(core, self.q, self.weight)).argmax(-1).T.numpy()
        heading, speed = self.motion.velocity(core)
        return heading, speed, sensor


def restore_policy(name: str, scenario: Scenario, config: Mapping[str, Any],
                   weights: Mapping[str, Any], deterministic: bool | None = None,
                   matching_weight: str = LEGACY_WEIGHT) -> DQNPolicy:
    """The greedy policy saved in a ``policy.pt`` (its config mapping and Q weights, its
    features' ``matching_weight``); a greedy policy has no sampling, so ``deterministic``
    does not apply."""
    from mfg.runs.config import from_mapping

    config = dict(config)
    if "arch" not in config:  # saved before the sensor-centric MADQN: the paper's design
        config.update(arch="flat", reward="team", double=False)
    cfg = from_mapping(DQNConfig, config)
    q = build_qnet(scenario, cfg)
    q.load_state_dict(weights)
    return DQNPolicy(q, CircularMotion(cfg.circle_radius_frac, cfg.circle_speed_frac), name,
                     matching_weight)
