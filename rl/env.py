"""PettingZoo ``ParallelEnv`` over one episode of the batched core (B = 1).

Per agent: a hybrid action ``{"move": [heading rad, speed m/s], "sensor": j}``, an observation
and a reward; ``state()`` is the global state. Observations: ``observation="flat"`` (own
position, all AoIs, the mean field of the other agents' last actions, t/T) or ``"sensor"``, the
learners' sensor-centric layout (:mod:`rl.sensor_obs`: J rows of per-sensor features, then the
context, flattened into one Box; ``obs[:J*F].reshape(J, F)`` recovers the rows). Rewards:
``reward="team"`` (−c(t) for every agent) or ``"difference"`` (each agent's exact one-slot
counterfactual, :func:`rl.sensor_obs.difference_reward`). Speeds outside [0, v_max] are
clipped and headings wrapped into [−π, π]; both are counted in ``infos[agent]["clipped"]``.
Malformed actions raise ``ValueError`` naming the agent. ``action="sensor"`` is the discrete
variant of the task (:mod:`rl.discrete_task`): a ``Discrete(J)`` action per agent, the sensor
to poll, with the motion set by a fixed rule (``motion="hover"``: speed 0) — for trainers
that take discrete actions only (BenchMARL, :mod:`rl.benchmarl_task`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from mfg.runs.config import from_mapping, to_mapping
from mfg.system.layouts import seed_streams
from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.discrete_task import motion_rule
from rl.sensor_obs import SENSOR_FEATURES, difference_reward, obs_size, sensor_observation

OBSERVATIONS = ("flat", "sensor")
REWARDS = ("team", "difference")
ACTIONS = ("hybrid", "sensor")  # hybrid: heading, speed and sensor; sensor: the discrete variant


class UAVSwarmEnv(ParallelEnv):
    """I UAVs polling J sensors to keep their Age of Information low (docs/model.md §3)."""

    metadata = {"name": "mfaoi_uav_swarm_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, scenario: Scenario | None = None, render_mode: str | None = None,
                 observation: str = "flat", reward: str = "team", action: str = "hybrid",
                 motion: str = "hover") -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode = {render_mode!r} is not supported: expected None")
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation = {observation!r}: expected one of {OBSERVATIONS}")
        if reward not in REWARDS:
            raise ValueError(f"reward = {reward!r}: expected one of {REWARDS}")
        if action not in ACTIONS:
            raise ValueError(f"action = {action!r}: expected one of {ACTIONS}")
        self.observation, self.reward, self.action = observation, reward, action
        self._motion = motion_rule(motion)
        self.render_mode = None
        self.scenario = scenario or Scenario()
        self.core = SwarmCore(self.scenario, batch_size=1)
        sc = self.scenario
        self.possible_agents = [f"uav_{i}" for i in range(sc.num_uavs)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        dim = obs_size(sc.num_sensors) if observation == "sensor" else self.core.obs_dim
        high = np.ones(dim, dtype=np.float32)
        if observation == "sensor":  # dist / L reaches sqrt(2) across the diagonal
            rows = high[:sc.num_sensors * len(SENSOR_FEATURES)].reshape(sc.num_sensors, -1)
            rows[:, SENSOR_FEATURES.index("dist")] = math.sqrt(2.0)
            rows[:, SENSOR_FEATURES.index("slack")] = 2.0  # u_i + psi_j, each at most 1
        obs_space = spaces.Box(-np.ones(dim, dtype=np.float32), high, dtype=np.float32)
        act_space = spaces.Dict({
            "move": spaces.Box(np.array([-math.pi, 0.0], dtype=np.float32),
                               np.array([math.pi, sc.v_max], dtype=np.float32), dtype=np.float32),
            "sensor": spaces.Discrete(sc.num_sensors),
        })
        if action == "sensor":
            act_space = spaces.Discrete(sc.num_sensors)
        # PettingZoo requires the same space object on every call.
        self.observation_spaces = {a: obs_space for a in self.possible_agents}
        self.action_spaces = {a: act_space for a in self.possible_agents}
        n_state = 2 * sc.num_uavs + sc.num_sensors + 1  # SwarmCore.global_state()
        self.state_space = spaces.Box(-1.0, 1.0, shape=(n_state,), dtype=np.float32)
        self._rng = np.random.default_rng(seed_streams(sc.seed)[1])
        self._clipped = 0

    def observation_space(self, agent: str) -> spaces.Space:
        """The observation space of ``agent`` (PettingZoo API)."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        """The hybrid action space of ``agent``: move (heading, speed) and sensor (PettingZoo
        API)."""
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode (seeded when ``seed`` is given); returns every agent's observation and
        info."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.core.reset(self._rng)
        self.agents = list(self.possible_agents)
        self._clipped = 0
        obs = self._observations()
        infos = {a: self._info(a, 0.0, 0) for a in self.agents}
        return obs, infos

    def _observations(self) -> dict[str, np.ndarray]:
        o = (sensor_observation(self.core) if self.observation == "sensor"
             else self.core.observations())[0]
        return {a: o[i] for a, i in self._index.items()}

    def _info(self, agent: str, cost: float, clipped_now: int) -> dict[str, Any]:
        return {"aoi": self.core.state.aoi[0].copy(), "cost": cost,
                "clipped": clipped_now, "clipped_total": self._clipped}

    def _parse(self, actions: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        missing = [a for a in self.agents if a not in actions]
        unknown = [a for a in actions if a not in self._index]
        if missing or unknown:
            raise ValueError(f"actions must have one entry per live agent; missing {missing},"
                             f" unknown {unknown}")
        n, j = self.scenario.num_uavs, self.scenario.num_sensors
        move = np.zeros((n, 2))
        sensor = np.zeros(n, dtype=np.int64)
        if self.action == "sensor":  # the discrete variant: a sensor each, motion by the rule
            actions = {a: {"move": (0.0, 0.0), "sensor": k} for a, k in actions.items()}
        for agent, act in actions.items():
            i = self._index[agent]
            try:
                mv = np.asarray(act["move"], dtype=float).reshape(-1)
                k = act["sensor"]
            except (TypeError, KeyError, IndexError, ValueError):
                raise ValueError(f"action of {agent} must be {{'move': [heading, speed],"
                                 f" 'sensor': int}}, got {act!r}") from None
            if mv.shape != (2,) or not np.all(np.isfinite(mv)):
                raise ValueError(f"action of {agent}: 'move' must be 2 finite numbers, got {mv}")
            if isinstance(k, np.ndarray) and k.shape == ():
                k = k.item()
            if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
                raise ValueError(f"action of {agent}: 'sensor' must be an integer, got {k!r}")
            if not 0 <= int(k) < j:
                raise ValueError(f"action of {agent}: sensor {int(k)} out of range [0, {j - 1}]")
            move[i], sensor[i] = mv, int(k)
        if self.action == "sensor":
            heading, speed = self._motion(self.core, sensor[None])
            return heading[0], speed[0], sensor
        return move[:, 0], move[:, 1], sensor

    def step(self, actions: dict[str, Any]):
        """Step every agent's action for one slot; returns observations, rewards, terminations,
        truncations and infos (PettingZoo API)."""
        if not self.agents:
            raise RuntimeError("the episode is over: call reset()")
        heading, speed, sensor = self._parse(actions)
        wrapped = np.abs(heading) > math.pi
        heading = np.mod(heading + math.pi, 2 * math.pi) - math.pi
        removable = self.core.residual_age()
        res = self.core.step(heading[None], speed[None], sensor[None])
        clipped = res.clipped[0] | wrapped
        self._clipped += int(clipped.sum())
        cost = float(res.cost[0])
        obs = self._observations()
        if self.reward == "difference":
            per_uav = difference_reward(removable, sensor[None], res.success,
                                        self.core.aoi_scale)[0]
            rewards = {a: float(per_uav[self._index[a]]) for a in self.agents}
        else:
            rewards = {a: -cost for a in self.agents}
        terminations = {a: False for a in self.agents}
        truncations = {a: res.done for a in self.agents}
        infos = {a: self._info(a, cost, int(clipped[self._index[a]])) for a in self.agents}
        if res.done:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """The global state of the episode (the core's, batch element 0)."""
        return self.core.global_state()[0]

    def render(self) -> None:
        """No rendering: the figures are written by the commands (PettingZoo API)."""
        return None

    def close(self) -> None:
        """Nothing to release (PettingZoo API)."""
        pass


def parallel_env(scenario: Scenario | None = None, render_mode: str | None = None,
                 observation: str = "flat", reward: str = "team", action: str = "hybrid",
                 motion: str = "hover", **scenario_overrides: Any) -> UAVSwarmEnv:
    """The environment, e.g. ``parallel_env(num_uavs=5, num_sensors=20, layout="normal")``;
    ``observation="sensor", reward="difference"`` gives what the learners train on;
    ``action="sensor"`` the discrete variant (sensor choice only, motion by ``motion``)."""
    if scenario_overrides:
        base = {} if scenario is None else to_mapping(scenario)
        scenario = from_mapping(Scenario, {**base, **scenario_overrides})
    return UAVSwarmEnv(scenario, render_mode=render_mode, observation=observation,
                       reward=reward, action=action, motion=motion)
