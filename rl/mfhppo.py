"""MF-HPPO (paper §V) and its PPO baselines, trained on the batched simulator.

One iteration, top to bottom (CleanRL ``ppo_continuous_action.py`` style):
1. rollout: ``num_envs`` episodes of ``episode_slots`` slots stepped together in
   :class:`~rl.core.SwarmCore`; every UAV observes (:func:`observe`) and samples a hybrid
   action (:func:`act`), its sensor optionally announced and revised in ``announce_rounds``
   rounds (:func:`announce_and_revise`); the LSTM state before each step is recorded; the
   reward is per UAV (the difference reward, :func:`rl.sensor_obs.difference_reward`) or the
   team's -c(t);
2. advantages: GAE per agent with the critic's values (de-normalised when ``value_norm``); the
   episode ends at the horizon, so nothing is bootstrapped past it (t/T is in the observation);
3. update: up to ``epochs`` passes over the rollout cut into sequences of ``seq_len`` slots, in
   ``num_minibatches`` minibatches, stopped early once the approximate KL passes
   1.5 ``target_kl``; each sequence runs through the LSTM in one call from its recorded state;
   PPO-clip on the hybrid log-probability, critic loss on normalised targets, entropy bonus.
   With per-agent networks (arch = flat, shared = false) the loss is the sum over agents of each
   agent's own loss (Adam is elementwise, so this equals I separate optimisers) with per-agent
   gradient clipping.

The acting side (the network, one slot's decision, the trained policy) is :mod:`rl.ppo_policy`.
"""

from __future__ import annotations

import copy
import time
from typing import Any

import numpy as np
import torch

from mfg.system.scenario import Scenario
from rl.actor_critic import ActorCritic, clip_grad_per_agent
from rl.announce import rejected_log_prob
from rl.auto_guide import settle_guide, teacher_folder
from rl.buffer import Rollout, Sequences, to_sequences
from rl.core import SwarmCore
from rl.evaluate import run_episodes
from rl.final_check import FinalCheck, keep_better
from rl.gae import gae
from rl.guide import anneal, load_guide
from rl.indices import DEFAULT_WEIGHT, make_weight
from rl.ppo import RunningMeanStd, normalise, ppo_clip_loss
from rl.ppo_policy import PPOPolicy, act, build_network
from rl.seeding import trainer_streams
from rl.sensor_net import SensorActorCritic
from rl.sensor_obs import delivery_counts, difference_reward, lasting_reward, reach_potential
from rl.teacher_motion import preload
from rl.train_config import PPOConfig, guide_parts


class PPOTrainer:
    """Trains one of ``mfhppo``, ``mfhppo-nolstm``, ``ppo`` (switches in the config)."""

    def __init__(self, scenario: Scenario, cfg: PPOConfig, seed: int,
                 matching_weight: str = DEFAULT_WEIGHT) -> None:
        cfg.check_scenario(scenario.episode_slots)
        # ppo.guide = auto: the teacher chosen on episodes of its own stream (rl/auto_guide.py;
        # train-rl settles it before this, to record the choice in the run's folder); an
        # equilibrium solved here lives in a temporary folder until the guide has loaded it
        with teacher_folder(cfg) as folder:
            cfg, self.teacher_search = settle_guide(scenario, cfg, seed, folder)
            self.guide = load_guide(cfg, scenario, matching_weight)
            preload(cfg, matching_weight)  # the residual's teacher (rl/teacher_motion.py)
        self.scenario, self.cfg, self.seed = scenario, cfg, seed
        # the assignment features' weight (rl.indices), recorded in policy.pt
        self.matching_weight, self.weight = matching_weight, make_weight(matching_weight)
        # ---- seeding: one seed, independent streams for episodes, weights and sampling ----
        self.env_rng, self.gen = trainer_streams(seed, algo_tag=4)
        # ---- simulator, networks, optimiser ----
        self.core = SwarmCore(scenario, cfg.num_envs)
        self.net = self.build_network(scenario, cfg)
        self.value_norm = RunningMeanStd() if cfg.value_norm else None
        # fused: one kernel over all parameters (measured 2-3x faster than the default here)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=cfg.lr, eps=cfg.adam_eps,
                                    fused=True)
        self.episodes_done = 0
        self.iteration = 0
        # ---- the solved mean field as a guide (ppo.guide, rl/guide.py: loaded above) ----
        parts = guide_parts(cfg.guide)
        self.guide_stats = (self.guide.behaviour_clone(self.net, cfg, seed)
                            if "warm" in parts else {})
        self.guide_kl = "kl" in parts
        # the warm start's weights: the final check (rl/final_check.py) puts them back where they
        # score surely lower than the trained ones; rebuilt alike on resume (own streams)
        self.warm_start = copy.deepcopy(self.net.state_dict()) if "warm" in parts else None
        self.final_check: FinalCheck | None = None
        self._teacher_core = None  # guide_filter = episode: the teacher's twin episodes
        self._teacher_rng = np.random.default_rng(np.random.SeedSequence([seed, 34, 9]))
        # potential-based shaping terms (weight, Phi(core) -> (B, I)); Phi = 0 past the horizon
        self.shapers = ([(cfg.shaping, reach_potential)] if cfg.shaping else []) + (
            [(cfg.guide_value_weight, self.guide.value_potential)] if "value" in parts else [])

    @property
    def episodes_per_iteration(self) -> int:
        """Episodes simulated per :meth:`iterate` (``num_envs``)."""
        return self.cfg.num_envs

    def build_network(self, scenario: Scenario, cfg: PPOConfig) -> torch.nn.Module:
        """The trained network: every UAV's (a subclass may train fewer,
        compare/certify/certificates.py)."""
        return build_network(scenario, cfg)

    def _denormalise(self, value: torch.Tensor) -> torch.Tensor:
        return value if self.value_norm is None else self.value_norm.denormalise(value)

    # ----- 1. rollout ----------------------------------------------------------------------
    @torch.no_grad()
    def collect(self) -> tuple[Rollout, np.ndarray]:
        """Roll out ``num_envs`` episodes with the current policy; returns the rollout and the per-
        slot team cost (slots, episodes)."""
        core, net, sc, cfg = self.core, self.net, self.scenario, self.cfg
        steps, batch = sc.episode_slots, cfg.num_envs
        teacher_cost = self.teacher_costs() if self.cfg.guide_filter == "episode" and \
            self.guide_kl else None  # the same episodes: before the learner's draw
        core.reset(self.env_rng)
        self.weight.reset(core)
        state = net.initial_state(batch)
        rec: dict[str, list[torch.Tensor]] = {k: [] for k in
                                               ("obs", "u", "sensor", "logp", "value", "h", "c")}
        costs = np.empty((steps, batch))
        rewards = np.empty((steps, sc.num_uavs, batch), dtype=np.float32)
        masks: dict[str, list[torch.Tensor]] = {"mask": [], "rejected": [], "rejected_mask": [],
                                                "teacher": []}
        record = self.guide_kl and self.guide.recorded  # the teacher's own acts as targets
        potentials = [phi(core) for _, phi in self.shapers]  # Phi(s_t), shaping only
        if cfg.reward == "lasting":  # each slot's credit, sensors and deliveries
            credit = np.empty_like(rewards)
            sensors = np.empty((steps, sc.num_uavs, batch), dtype=np.int64)
            delivered = np.empty((steps, batch, sc.num_sensors), dtype=bool)
        for t in range(steps):
            rec["h"].append(state[0])
            rec["c"].append(state[1])
            step = act(net, core, cfg, state, self.gen, weight=self.weight)
            if record:
                step["teacher"] = self.guide.action_targets(core)[None]
            state = step["state"]
            removable = core.residual_age()  # what a delivery removes, before the slot
            res = core.step(*step["action"])
            costs[t] = res.cost
            if cfg.reward == "team":
                rewards[t] = (-res.cost / core.aoi_scale)[None, :]
            else:
                one_slot = difference_reward(removable, step["action"][2], res.success,
                                             core.aoi_scale).T
                rewards[t] = one_slot if cfg.reward == "difference" else 0.0
            if cfg.reward == "lasting":  # credited once the episode's deliveries are known
                credit[t], sensors[t] = one_slot, step["action"][2].T
                delivered[t] = delivery_counts(step["action"][2], res.success,
                                               sc.num_sensors) > 0
            if step["charge"] is not None:  # the displaced UAVs' loss (announce_charge)
                rewards[t] -= step["charge"].T
            for k, (weight, phi) in enumerate(self.shapers):  # gamma Phi(s') - Phi(s)
                following = None if res.done else phi(core)  # Phi = 0 past the horizon
                after = 0.0 if following is None else cfg.gamma * following
                rewards[t] += weight * (after - potentials[k]).T
                potentials[k] = following  # the next slot's Phi(s): computed once
            step["value"] = self._denormalise(step["value"])
            for k in ("obs", "u", "sensor", "logp", "value"):
                rec[k].append(step[k][0])
            for k, parts in masks.items():
                if step.get(k) is not None:
                    parts.append(step[k][0])
        if cfg.reward == "lasting":
            rewards += lasting_reward(credit, sensors, delivered, cfg.gamma)
        starts = torch.zeros(steps, batch, dtype=torch.bool)
        starts[0] = True
        roll = Rollout(**{k: torch.stack(v) for k, v in rec.items()},
                       reward=torch.from_numpy(rewards), starts=starts,
                       **{k: torch.stack(v) if v else None for k, v in masks.items()})
        if teacher_cost is not None:  # the KL where the teacher's episode had the lower AoI
            better = torch.from_numpy(teacher_cost < costs.mean(axis=0)).float()
            roll.guide_weight = better.expand(steps, sc.num_uavs, batch).contiguous()
        return roll, costs

    def teacher_costs(self) -> np.ndarray:
        """(B,) the guide's teacher's average AoI on the episodes the next rollout draws (a
        copy of the episode stream: common random numbers; its own poll stream)."""
        twin = copy.deepcopy(self.env_rng)
        if self._teacher_core is None:
            self._teacher_core = SwarmCore(self.scenario, self.cfg.num_envs)
        cost, _ = run_episodes(self.guide.controller(), self._teacher_core, twin,
                               self._teacher_rng)
        return cost.mean(axis=0)

    # ----- 2. advantages -------------------------------------------------------------------
    def advantages(self, roll: Rollout) -> None:
        """GAE advantages and returns of the rollout, per agent (stored on it); updates the value
        normaliser."""
        steps, agents, batch = roll.sensor.shape
        dones = torch.zeros(steps, 1, batch, dtype=torch.bool)
        dones[-1] = True  # the horizon: nothing to bootstrap
        roll.advantages, roll.returns = gae(roll.reward, roll.value, dones,
                                            torch.zeros(agents, batch), self.cfg.gamma,
                                            self.cfg.gae_lambda)
        if self.value_norm is not None:
            self.value_norm.update(roll.returns)

    # ----- 3. update -----------------------------------------------------------------------
    def update(self, roll: Rollout) -> dict[str, float]:
        """PPO epochs over the rollout's sequences in minibatches, stopped early past the KL target;
        returns the mean losses and statistics."""
        cfg, net = self.cfg, self.net
        seqs = to_sequences(roll, cfg.sequence_length(roll.sensor.shape[0]))
        sums: dict[str, float] = {}
        n = epochs_run = 0
        stop = False
        beta = anneal(cfg.guide_coef, cfg.guide_anneal, self.episodes_done) if self.guide_kl \
            else 0.0
        for _epoch in range(cfg.epochs):
            perm = torch.randperm(seqs.count, generator=self.gen)
            for idx in perm.chunk(cfg.num_minibatches):
                mb = seqs.select(idx)
                advantages = normalise(mb.advantages)  # over the whole minibatch
                self.opt.zero_grad(set_to_none=True)
                mb_sums: dict[str, float] = {}
                for agents in self._agent_chunks(mb.obs.shape):
                    # the loss is a mean over agents: each chunk's share, its gradient added
                    for k, v in self._chunk_loss(mb, advantages, agents, beta).items():
                        mb_sums[k] = mb_sums.get(k, 0.0) + v
                if isinstance(net, ActorCritic):
                    clip_grad_per_agent(net, cfg.max_grad_norm)
                else:
                    torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.max_grad_norm)
                self.opt.step()
                for k, v in mb_sums.items():
                    sums[k] = sums.get(k, 0.0) + v
                n += 1
                if cfg.target_kl and mb_sums["approx_kl"] > 1.5 * cfg.target_kl:
                    stop = True  # the policy moved far enough from the one that acted
                    break
            epochs_run += 1
            if stop:
                break
        out = {k: v / n for k, v in sums.items()}
        out["epochs_run"] = epochs_run
        if self.guide_kl:
            out["guide_beta"] = beta
        var = float(roll.returns.var())
        out["explained_var"] = (float("nan") if var == 0 else
                                1.0 - float((roll.returns - roll.value).var()) / var)
        return out

    def _agent_chunks(self, shape: torch.Size) -> list[slice]:
        """The agent ranges of one minibatch's forward and backward passes: all agents at once,
        or, on the shared sensor network, groups of at most ``cfg.update_pairs`` (UAV, sensor)
        pairs. The per-pair activations then stay small (below glibc's 32 MB mmap threshold
        and nearer the cache at J = 400), so the update's cost grows with the pairs and no
        faster; the gradient is the same up to float rounding (the loss is a mean over
        agents, each agent's sequence runs on its own)."""
        steps, agents, batch = shape[:3]
        net = self.net
        if not isinstance(net, SensorActorCritic) or net.embedding is not None:
            return [slice(0, agents)]
        per_agent = steps * batch * net.num_sensors
        size = max(1, min(agents, self.cfg.update_pairs // max(per_agent, 1)))
        return [slice(a, min(a + size, agents)) for a in range(0, agents, size)]

    def _chunk_loss(self, mb: Sequences, advantages: torch.Tensor, agents: slice, beta: float
                    ) -> dict[str, float]:
        """Backpropagate the agents ``agents``' share of one minibatch's PPO loss (gradients
        accumulate); returns their statistics weighted by their share of the agents."""
        cfg, net = self.cfg, self.net
        total = mb.obs.shape[1]
        share = (agents.stop - agents.start) / total

        def part(t: torch.Tensor | None, dim: int = 1) -> torch.Tensor | None:
            return None if t is None else t.narrow(dim, agents.start, agents.stop - agents.start)

        obs = part(mb.obs)
        sensor = part(mb.sensor)
        dist, value, _ = net(obs, (part(mb.h0, 0), part(mb.c0, 0)), mb.starts)
        guide = 0.0  # toward the MFG policy (ppo.guide = kl), before any announce mask
        if self.guide_kl:  # logged after the annealing too: the distance to the MFG's
            recorded = None if mb.teacher is None else self.guide.unpack(part(mb.teacher))
            kl, l2 = self.guide.loss(dist, obs, sensor, recorded)
            guide = beta * (kl + l2)
            if cfg.guide_filter == "advantage":  # PPO keeps what beat its baseline
                guide = guide * (part(advantages) <= 0)
            elif mb.guide_weight is not None:  # the episodes the teacher did better
                guide = guide * part(mb.guide_weight)
        free = dist
        if mb.mask is not None:  # the sensors excluded from each announced draw
            dist = dist.masked(part(mb.mask))
        logp = dist.log_prob(part(mb.u), sensor)
        if mb.rejected is not None:  # the claims lost earlier in the slot (announce_logp)
            logp = logp + rejected_log_prob(free.logits, part(mb.rejected),
                                            part(mb.rejected_mask))
        pg, stats = ppo_clip_loss(logp, part(mb.logp), part(advantages), cfg.clip)
        returns = part(mb.returns)
        target = returns if self.value_norm is None else self.value_norm.normalise(returns)
        v_loss = 0.5 * (value - target).pow(2)
        entropy = dist.entropy(cfg.entropy_mode)
        per_agent = (pg + cfg.vf_coef * v_loss - cfg.ent_coef * entropy + guide).mean(dim=(0, 2))
        loss = per_agent.sum() / total if net.shared else per_agent.sum()
        loss.backward()
        with torch.no_grad():
            out = {k: share * float(v) for k, v in (
                ("pg_loss", pg.mean()), ("v_loss", v_loss.mean()),
                ("entropy", entropy.mean()), ("entropy_c", dist.entropy_continuous().mean()),
                ("entropy_d", dist.entropy_discrete().mean()),
                ("approx_kl", stats.approx_kl), ("clip_fraction", stats.clip_fraction),
                *((("guide_kl", kl.mean()), ("guide_l2", l2.mean())) if self.guide_kl
                  else ()))}
        return out

    def iterate(self) -> dict[str, Any]:
        """One rollout and one update; returns the iteration's metrics row."""
        t0 = time.perf_counter()
        if self.cfg.log_std_decay:
            self.cap_log_std()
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

    @torch.no_grad()
    def cap_log_std(self) -> None:
        """Cap the continuous head's log-std (heading, speed) at its initial value minus
        ``log_std_decay`` x the share of ``log_std_decay_episodes`` done (``ppo.log_std_decay``):
        applied before the rollout, so the rollout's log-probabilities are the capped policy's
        and PPO's ratio stays exact. A function of the episodes done: a resumed run caps alike."""
        cfg = self.cfg
        done = min(1.0, self.episodes_done / cfg.log_std_decay_episodes)
        start = torch.tensor([cfg.heading_log_std, cfg.init_log_std])
        log_std = self.net.log_std
        log_std.copy_(torch.minimum(log_std, start - cfg.log_std_decay * done))

    def finish(self) -> FinalCheck | None:
        """At the end of training: keep the trained network, or its warm start where that
        scores surely lower (paired 95% CI) on ``guide_final_check`` episodes of its own
        stream (rl/final_check.py); None where there is no warm start or the check is off."""
        if self.warm_start is not None and self.cfg.guide_final_check:
            self.final_check = keep_better(self, self.warm_start, self.cfg.guide_final_check)
        return self.final_check

    # ----- checkpoints ---------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed run needs (network, optimiser, value normaliser, generators,
        counters), plain data and tensors only."""
        return {"net": self.net.state_dict(), "opt": self.opt.state_dict(),
                "value_norm": None if self.value_norm is None else self.value_norm.state_dict(),
                "env_rng": self.env_rng.bit_generator.state, "gen": self.gen.get_state(),
                "torch_rng": torch.get_rng_state(), "episodes_done": self.episodes_done,
                "iteration": self.iteration,
                "final_check": None if self.final_check is None else self.final_check.as_dict()}

    def load_state_dict(self, s: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict` to resume a run."""
        self.net.load_state_dict(s["net"])
        self.opt.load_state_dict(s["opt"])
        if self.value_norm is not None:
            self.value_norm.load_state_dict(s["value_norm"])
        self.env_rng.bit_generator.state = s["env_rng"]
        self.gen.set_state(s["gen"])
        torch.set_rng_state(s["torch_rng"])
        self.episodes_done, self.iteration = s["episodes_done"], s["iteration"]
        found = s.get("final_check")  # absent in a checkpoint written before the check
        self.final_check = None if found is None else FinalCheck(**found)

    def weights(self) -> dict[str, Any]:
        """The actor-critic's weights (what ``policy.pt`` stores)."""
        return self.net.state_dict()

    def policy(self, name: str = "mfhppo") -> PPOPolicy:
        """The current network as a policy, sampling unless ``deterministic_eval``."""
        return PPOPolicy(self.net, self.cfg, self.cfg.deterministic_eval, name,
                         self.matching_weight)


