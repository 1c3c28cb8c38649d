"""MF-HPPO (paper §V) and its PPO baselines, trained on the batched simulator.

One iteration, top to bottom (CleanRL ``ppo_continuous_action.py`` style):
1. rollout: ``num_envs`` episodes of ``episode_slots`` slots stepped together in
   :class:`~rl.core.SwarmCore`; every UAV samples a hybrid action from its own network;
   the LSTM state before each step is recorded;
2. advantages: GAE on the shared reward -cost / aoi_scale, per agent with its own critic; the
   episode ends at the horizon, so nothing is bootstrapped past it (t/T is in the observation);
3. update: ``epochs`` passes over the rollout cut into sequences of ``seq_len`` slots, in
   ``num_minibatches`` minibatches; each sequence runs through the LSTM in one call from its
   recorded state; PPO-clip on the hybrid log-probability, critic loss, entropy bonus; the
   sum over agents of each agent's own loss (per-agent networks are separate learners, and
   Adam is elementwise, so this equals I separate optimisers), per-agent gradient clipping.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from mfg.scenario import Scenario
from rl.actor_critic import ActorCritic, clip_grad_per_agent
from rl.buffer import Rollout, to_sequences
from rl.core import SwarmCore
from rl.distributions import to_env_action
from rl.gae import gae
from rl.ppo import normalise, ppo_clip_loss
from rl.seeding import trainer_streams
from rl.train_config import PPOConfig


def build_network(scenario: Scenario, cfg: PPOConfig) -> ActorCritic:
    return ActorCritic(scenario.num_uavs, scenario.num_sensors, hidden=cfg.hidden,
                       layers=cfg.layers, lstm_hidden=cfg.lstm_hidden, use_lstm=cfg.use_lstm,
                       mean_field=cfg.mean_field, shared=cfg.shared, embedding=cfg.embedding,
                       init_log_std=cfg.init_log_std,
                       extra_obs=scenario.num_sensors if cfg.link_obs else 0)


def observe(core: SwarmCore, link_obs: bool = False) -> torch.Tensor:
    """(1, I, B, obs_dim): the core's observations as one time step, agent axis second; with
    ``link_obs`` followed by p_link(d_ij) from each UAV to every sensor (J more features)."""
    obs = core.observations()
    if link_obs:
        diff = core.state.pos[:, :, None, :] - core.sensors[None, None, :, :]
        link = core.p_link(np.sqrt((diff * diff).sum(-1))).astype(np.float32)
        obs = np.concatenate([obs, link], axis=-1)
    return torch.from_numpy(obs).permute(1, 0, 2).unsqueeze(0)


def env_action(u: torch.Tensor, sensor: torch.Tensor, v_max: float,
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step's (I, B) actions -> the core's (B, I) heading, speed, sensor arrays."""
    heading, speed = to_env_action(u.double(), v_max)
    return heading.T.numpy(), speed.T.numpy(), sensor.T.numpy()


class PPOTrainer:
    """Trains one of ``mfhppo``, ``mfhppo-nolstm``, ``ppo`` (switches in the config)."""

    def __init__(self, scenario: Scenario, cfg: PPOConfig, seed: int) -> None:
        cfg.check_scenario(scenario.episode_slots)
        self.scenario, self.cfg, self.seed = scenario, cfg, seed
        # ---- seeding: one seed, independent streams for episodes, weights and sampling ----
        self.env_rng, self.gen = trainer_streams(seed, algo_tag=4)
        # ---- simulator, networks, optimiser ----
        self.core = SwarmCore(scenario, cfg.num_envs)
        self.net = build_network(scenario, cfg)
        # fused: one kernel over all parameters (measured 2-3x faster than the default here)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=cfg.lr, eps=cfg.adam_eps,
                                    fused=True)
        self.episodes_done = 0
        self.iteration = 0

    @property
    def episodes_per_iteration(self) -> int:
        return self.cfg.num_envs

    # ----- 1. rollout ----------------------------------------------------------------------
    @torch.no_grad()
    def collect(self) -> tuple[Rollout, np.ndarray]:
        core, net, sc = self.core, self.net, self.scenario
        steps, batch = sc.episode_slots, self.cfg.num_envs
        core.reset(self.env_rng)
        state = net.initial_state(batch)
        rec: dict[str, list[torch.Tensor]] = {k: [] for k in
                                               ("obs", "u", "sensor", "logp", "value", "h", "c")}
        costs = np.empty((steps, batch))
        for t in range(steps):
            obs = observe(core, self.cfg.link_obs)
            rec["h"].append(state[0])
            rec["c"].append(state[1])
            dist, value, state = net(obs, state)
            u, sensor = dist.sample(self.gen)
            logp = dist.log_prob(u, sensor)
            costs[t] = core.step(*env_action(u[0], sensor[0], sc.v_max)).cost
            for k, v in (("obs", obs), ("u", u), ("sensor", sensor), ("logp", logp),
                         ("value", value)):
                rec[k].append(v[0])
        starts = torch.zeros(steps, batch, dtype=torch.bool)
        starts[0] = True
        reward = torch.from_numpy(-costs / core.aoi_scale).float()
        roll = Rollout(**{k: torch.stack(v) for k, v in rec.items()}, reward=reward,
                       starts=starts)
        return roll, costs

    # ----- 2. advantages -------------------------------------------------------------------
    def advantages(self, roll: Rollout) -> None:
        steps, agents, batch = roll.sensor.shape
        dones = torch.zeros(steps, 1, batch, dtype=torch.bool)
        dones[-1] = True  # the horizon: nothing to bootstrap
        rewards = roll.reward[:, None, :].expand(steps, agents, batch)
        roll.advantages, roll.returns = gae(rewards, roll.value, dones,
                                            torch.zeros(agents, batch), self.cfg.gamma,
                                            self.cfg.gae_lambda)

    # ----- 3. update -----------------------------------------------------------------------
    def update(self, roll: Rollout) -> dict[str, float]:
        cfg, net = self.cfg, self.net
        seqs = to_sequences(roll, cfg.sequence_length(roll.sensor.shape[0]))
        sums: dict[str, float] = {}
        n = 0
        for _epoch in range(cfg.epochs):
            perm = torch.randperm(seqs.count, generator=self.gen)
            for idx in perm.chunk(cfg.num_minibatches):
                mb = seqs.select(idx)
                dist, value, _ = net(mb.obs, (mb.h0, mb.c0), mb.starts)
                logp = dist.log_prob(mb.u, mb.sensor)
                pg, stats = ppo_clip_loss(logp, mb.logp, normalise(mb.advantages), cfg.clip)
                v_loss = 0.5 * (value - mb.returns).pow(2)
                entropy = dist.entropy(cfg.entropy_mode)
                per_agent = (pg + cfg.vf_coef * v_loss - cfg.ent_coef * entropy).mean(dim=(0, 2))
                loss = per_agent.mean() if cfg.shared else per_agent.sum()
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                clip_grad_per_agent(net, cfg.max_grad_norm)
                self.opt.step()
                with torch.no_grad():
                    for k, v in (("pg_loss", pg.mean()), ("v_loss", v_loss.mean()),
                                 ("entropy", entropy.mean()),
                                 ("entropy_c", dist.entropy_continuous().mean()),
                                 ("entropy_d", dist.entropy_discrete().mean()),
                                 ("approx_kl", stats.approx_kl),
                                 ("clip_fraction", stats.clip_fraction)):
                        sums[k] = sums.get(k, 0.0) + float(v)
                n += 1
        out = {k: v / n for k, v in sums.items()}
        var = float(roll.returns.var())
        out["explained_var"] = (float("nan") if var == 0 else
                                1.0 - float((roll.returns - roll.value).var()) / var)
        return out

    def iterate(self) -> dict[str, Any]:
        """One rollout and one update; returns the iteration's metrics row."""
        t0 = time.perf_counter()
        roll, costs = self.collect()
        self.advantages(roll)
        stats = self.update(roll)
        dt = time.perf_counter() - t0
        self.iteration += 1
        self.episodes_done += self.cfg.num_envs
        steps = costs.size * self.scenario.num_uavs
        return {"episode": self.episodes_done, "iteration": self.iteration,
                "avg_aoi": float(costs.mean()),
                "return": float(roll.reward.sum(0).mean()), **stats,
                "agent_steps_per_s": steps / dt, "seconds": dt}

    # ----- checkpoints ---------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {"net": self.net.state_dict(), "opt": self.opt.state_dict(),
                "env_rng": self.env_rng.bit_generator.state, "gen": self.gen.get_state(),
                "torch_rng": torch.get_rng_state(), "episodes_done": self.episodes_done,
                "iteration": self.iteration}

    def load_state_dict(self, s: dict[str, Any]) -> None:
        self.net.load_state_dict(s["net"])
        self.opt.load_state_dict(s["opt"])
        self.env_rng.bit_generator.state = s["env_rng"]
        self.gen.set_state(s["gen"])
        torch.set_rng_state(s["torch_rng"])
        self.episodes_done, self.iteration = s["episodes_done"], s["iteration"]

    def policy(self, name: str = "mfhppo") -> Any:
        from rl.learned import PPOPolicy
        return PPOPolicy(self.net, self.scenario.v_max, self.cfg.deterministic_eval, name,
                         link_obs=self.cfg.link_obs)
