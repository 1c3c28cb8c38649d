"""The learned deviation of the deviation game (:mod:`rl.deviation_game`): MF-HPPO's network and
PPO update for UAV 0 alone against a frozen field (the MFG swarm of an ε-Nash certificate), its
best response; the run API trains it (:func:`rl.run_api.run`, ``DeviationGame(deviation=
"learned")``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from mfg.runs.config import UserInputError
from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.deviation_game import Action, own_slot_cost, with_deviation
from rl.distributions import to_env_action
from rl.mfhppo import PPOTrainer, build_network
from rl.observation import observe
from rl.policy import Policy
from rl.train_config import PPOConfig

# The frozen swarm's polls while training (a stream tag of rl.deviation_game.DEVIATOR_TAG's
# family)
TRAINING_FIELD_TAG = 1502


def check_learner(cfg: PPOConfig) -> None:
    """The best-response learner is MF-HPPO's sensor-centric network for one UAV, without the
    options that need the whole swarm's policy (announce rounds, myopic speed, shaping, a
    guide)."""
    for name, ok in (("arch", cfg.arch == "sensor"), ("announce_rounds", not cfg.announce_rounds),
                     ("speed", cfg.speed == "free"), ("shaping", not cfg.shaping),
                     ("guide", cfg.guide in ("none", "auto"))):
        if not ok:
            raise UserInputError(f"ppo.{name} = {getattr(cfg, name)!r} is not available for"
                                 " the deviating UAV's best response (it learns alone against"
                                 " the frozen MFG swarm): keep the default")


def deviator_action(core: SwarmCore, u: torch.Tensor, sensor: torch.Tensor,
                    cfg: PPOConfig) -> Action:
    """UAV 0's raw network output u (B, 2) and sensor (B,) -> heading, speed, sensor (B,), as
    :func:`rl.actions.env_action` maps a swarm's (relative heading: from the sensor's
    bearing)."""
    angle, speed = to_env_action(u.double(), core.scenario.v_max)
    angle, sensor_np = angle.numpy(), sensor.numpy()
    if cfg.heading == "relative":
        delta = core.sensors[sensor_np] - core.state.pos[:, 0]
        angle = angle + np.arctan2(delta[:, 1], delta[:, 0])
    return angle, speed.numpy(), sensor_np


class LearnedDeviation:
    """The trained best response acting for UAV 0 (its LSTM state kept between slots)."""

    def __init__(self, net: torch.nn.Module, cfg: PPOConfig, name: str = "learned") -> None:
        self.net, self.cfg, self.name = net, cfg, name
        self._gen = torch.Generator()
        self._state = None

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Start of an episode batch."""
        self._state = self.net.initial_state(core.batch_size)
        self._gen.manual_seed(int(rng.integers(0, 2**62)))

    @torch.no_grad()
    def act(self, core: SwarmCore, field: Action) -> Action:
        """UAV 0's action for this slot, (B,) each."""
        dist, _, self._state = self.net(observe(core, self.cfg)[:, :1], self._state)
        u, sensor = (dist.mode() if self.cfg.deterministic_eval else dist.sample(self._gen))
        return deviator_action(core, u[0, 0], sensor[0, 0], self.cfg)


class DeviationTrainer(PPOTrainer):
    """MF-HPPO's network and PPO update for UAV 0 alone; UAVs 1 … I − 1 fly ``field`` (the MFG
    controller of a certificate, polling by its model's rule) at every step. Its reward is
    minus its own cost, in the learner's units (× J / scale: the difference reward less the
    motion cost), so at I = 1 with ε = 0 it is the ordinary learner for one UAV, bit for
    bit."""

    def __init__(self, scenario: Scenario, cfg: PPOConfig, seed: int, field: Policy,
                 motion_cost: float) -> None:
        check_learner(cfg)
        # alone against the frozen swarm it has no teacher: auto is unguided here
        super().__init__(scenario, replace(cfg, guide="none"), seed)
        self.field = field
        self.field_rng = np.random.default_rng(np.random.SeedSequence([seed,
                                                                       TRAINING_FIELD_TAG]))
        self.motion_cost = motion_cost

    def build_network(self, scenario: Scenario, cfg: PPOConfig) -> torch.nn.Module:
        """One UAV's network (the deviator's), not the swarm's."""
        return build_network(replace(scenario, num_uavs=1), cfg)

    @torch.no_grad()
    def collect(self):
        """One rollout of num_envs episodes: UAV 0 samples from the network, the others fly the
        MFG controller; UAV 0's reward is minus its own cost (class doc)."""
        from rl.buffer import Rollout

        core, net, sc, cfg = self.core, self.net, self.scenario, self.cfg
        steps, batch = sc.episode_slots, cfg.num_envs
        core.reset(self.env_rng)
        self.field.reset(core, self.field_rng)
        state = net.initial_state(batch)
        rec: dict[str, list[torch.Tensor]] = {k: [] for k in
                                               ("obs", "u", "sensor", "logp", "value", "h", "c")}
        costs = np.empty((steps, batch))
        rewards = np.empty((steps, 1, batch), dtype=np.float32)
        for t in range(steps):
            rec["h"].append(state[0])
            rec["c"].append(state[1])
            obs = observe(core, cfg)[:, :1]  # (1, 1, B, D): UAV 0's
            dist, value, state = net(obs, state)
            u, sensor = dist.sample(self.gen)
            field = self.field.act(core)
            action = with_deviation(field, deviator_action(core, u[0, 0], sensor[0, 0], cfg))
            removable = core.residual_age()
            res = core.step(*action)
            costs[t] = res.cost
            own = own_slot_cost(core, removable, action[1][:, 0], action[2], res.success,
                                self.motion_cost)
            rewards[t, 0] = -own * core.num_sensors / core.aoi_scale
            for k, v in (("obs", obs), ("u", u), ("sensor", sensor), ("logp",
                         dist.log_prob(u, sensor)), ("value", self._denormalise(value))):
                rec[k].append(v[0])
        starts = torch.zeros(steps, batch, dtype=torch.bool)
        starts[0] = True
        roll = Rollout(**{k: torch.stack(v) for k, v in rec.items()},
                       reward=torch.from_numpy(rewards), starts=starts, mask=None)
        return roll, costs

    def deviation(self, name: str = "learned") -> LearnedDeviation:
        """The trained best response as a :class:`Deviation`."""
        return LearnedDeviation(self.net, self.cfg, name)
