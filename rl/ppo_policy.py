"""The acting side of MF-HPPO and its PPO baselines: the network a config names
(:func:`build_network`), one slot's decision of every UAV (:func:`act`, what the trainer's
rollouts and a trained policy both call) and the trained network as a policy
(:class:`PPOPolicy`, :func:`restore_policy`). The trainer is :mod:`rl.mfhppo`."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from mfg.system.scenario import Scenario
from rl.actions import env_action
from rl.actor_critic import ActorCritic
from rl.announce import announce_and_revise, displacement_charge, rejected_log_prob
from rl.core import SwarmCore
from rl.guide import teacher_rule
from rl.indices import DEFAULT_WEIGHT, LEGACY_WEIGHT, AssignmentWeight, make_weight
from rl.observation import chosen_sensors, observe_candidates
from rl.sensor_net import SensorActorCritic
from rl.teacher_motion import teacher_motion, uses_teacher_motion
from rl.train_config import PPOConfig, assignment_groups


def build_network(scenario: Scenario, cfg: PPOConfig) -> ActorCritic | SensorActorCritic:
    """The actor-critic ``cfg.arch`` names: the sensor-centric shared network or the paper's literal
    flat one (its speed bias set)."""
    if cfg.arch == "sensor":
        rows = cfg.candidates or scenario.num_sensors  # the rows each UAV scores
        return SensorActorCritic(scenario.num_uavs, rows, encoder=cfg.encoder,
                                 hidden=cfg.hidden, layers=cfg.layers,
                                 lstm_hidden=cfg.lstm_hidden, use_lstm=cfg.use_lstm,
                                 mean_field=cfg.mean_field, embedding=cfg.embedding,
                                 init_log_std=cfg.init_log_std, speed_bias=cfg.speed_bias,
                                 heading_log_std=cfg.heading_log_std,
                                 assignment=assignment_groups(cfg.assignment))
    net = ActorCritic(scenario.num_uavs, scenario.num_sensors, hidden=cfg.hidden,
                      layers=cfg.layers, lstm_hidden=cfg.lstm_hidden, use_lstm=cfg.use_lstm,
                      mean_field=cfg.mean_field, shared=cfg.shared,
                      embedding=max(cfg.embedding, 1), init_log_std=cfg.init_log_std,
                      heading_log_std=cfg.heading_log_std,
                      extra_obs=scenario.num_sensors if cfg.link_obs else 0)
    with torch.no_grad():
        net.actor_c.out.bias[..., 1] = cfg.speed_bias
    return net


def act(net: torch.nn.Module, core: SwarmCore, cfg: PPOConfig, state: Any,
        gen: torch.Generator | None, deterministic: bool = False,
        weight: AssignmentWeight | None = None) -> dict[str, Any]:
    """One slot's decision of every UAV from this slot's observation (its assignment features
    scored by ``weight``, default :data:`rl.indices.DEFAULT_WEIGHT`); with announce rounds
    the sensor comes from :func:`announce_and_revise`. Returns the network input ``obs``, the
    raw action ``u`` and ``sensor``, ``logp``, ``value`` (one time step, agent axis second),
    the sensors ``mask`` excluded from the final draw (or None), the claims lost earlier in the
    slot (``rejected``, ``rejected_mask``: :class:`rl.announce.Claims`; None unless
    ``announce_logp = claims``, their log-probabilities then in ``logp``), the ``charge`` (B,
    I) of :func:`rl.announce.displacement_charge` (None unless ``announce_charge`` and the
    difference reward), the claims
    of the rounds that were ``resolved`` (None without announce rounds), the next
    ``state`` and the core's ``action`` (heading, speed, sensor), each (B, I)."""
    obs, cand = observe_candidates(core, cfg, weight)  # cand: ppo.candidates (sensor_topk)
    dist, value, state = net(obs, state)
    mask = rejected = rejected_mask = charge = resolved = None
    if cfg.announce_rounds:
        link = core.p_link(core.distances())
        claims = announce_and_revise(dist, link, cfg.announce_rounds, gen, deterministic)
        sensor, mask, resolved = claims.sensor, claims.mask, claims.resolved
        if cfg.announce_logp == "claims":
            rejected, rejected_mask = claims.rejected, claims.rejected_mask
        if cfg.announce_charge and cfg.reward == "difference":  # the team's cost has it
            weight = link * (core.residual_age() / core.aoi_scale)[:, None, :]
            charge = displacement_charge(claims.resolved, link, weight, sensor[0].T.numpy())
        free, dist = dist, dist.masked(mask)
        u = dist.mean_given(sensor) if deterministic else dist.sample_continuous(sensor, gen)
    else:
        u, sensor = dist.mode() if deterministic else dist.sample(gen)
    logp = dist.log_prob(u, sensor)
    if rejected is not None:  # each lost claim under its own mask, from the unmasked logits
        logp = logp + rejected_log_prob(free.logits, rejected, rejected_mask)
    motion = (teacher_motion(cfg, core, getattr(weight, "name", DEFAULT_WEIGHT))
              if uses_teacher_motion(cfg) else None)  # a residual on the equilibrium's motion
    rule = teacher_rule(cfg) if cfg.speed == "teacher" and motion is None else None
    return {"obs": obs, "u": u, "sensor": sensor, "logp": logp,
            "value": value, "mask": mask, "rejected": rejected, "rejected_mask": rejected_mask,
            "charge": charge, "resolved": resolved, "state": state,
            "action": env_action(core, u[0], chosen_sensors(sensor[0], cand), cfg.heading,
                                 cfg.speed, rule, motion)}


class PPOPolicy:
    """MF-HPPO / PPO acting for every UAV of a SwarmCore batch (:func:`act`, the trainer's own
    decision step); keeps the LSTM state between slots and resets it at each episode start."""

    def __init__(self, net: torch.nn.Module, cfg: PPOConfig, deterministic: bool = True,
                 name: str = "mfhppo", matching_weight: str = DEFAULT_WEIGHT) -> None:
        self.net, self.cfg, self.deterministic, self.name = net, cfg, deterministic, name
        self.weight = make_weight(matching_weight)  # what its features were trained with
        self._state = None
        self._gen = torch.Generator()

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Zero the LSTM state for this batch and seed the policy's sampling generator from
        ``rng``."""
        self._state = self.net.initial_state(core.batch_size)
        self._gen.manual_seed(int(rng.integers(0, 2**62)))
        self.weight.reset(core)

    @torch.no_grad()
    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One slot's decision of every UAV (:func:`act`), carrying the LSTM state to the next
        slot."""
        if self._state is None or self._state[0].shape[1] != core.batch_size:
            raise RuntimeError("call reset(core, rng) at the start of each episode")
        step = act(self.net, core, self.cfg, self._state, self._gen, self.deterministic,
                   self.weight)
        self._state = step["state"]
        return step["action"]


def restore_policy(name: str, scenario: Scenario, config: Mapping[str, Any],
                   weights: Mapping[str, Any], deterministic: bool | None = None,
                   matching_weight: str = LEGACY_WEIGHT) -> PPOPolicy:
    """The policy saved in a ``policy.pt`` (its config mapping and network weights, its
    features' ``matching_weight``); ``deterministic`` overrides the config's
    ``deterministic_eval`` when given."""
    from mfg.runs.config import from_mapping

    cfg = from_mapping(PPOConfig, config)
    net = build_network(scenario, cfg)
    net.load_state_dict(weights)
    det = cfg.deterministic_eval if deterministic is None else deterministic
    return PPOPolicy(net, cfg, det, name, matching_weight)
