"""Our task in BenchMARL (TorchRL): the discrete variant (rl/discrete_task.py: each UAV chooses
its sensor, every UAV hovers) registered as a BenchMARL ``TaskClass``, BenchMARL's algorithms
trained on it with their default hyperparameters, and the trained policy wrapped as one of our
``Policy`` objects so that *our* evaluation (rl.evaluate, common random numbers) scores it.

Needs the optional extra: ``pip install -e '.[benchmarl]'``. A BenchMARL user runs our task as
(docs/rl.md, "Our task in BenchMARL")::

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from rl.benchmarl_task import uav_aoi_task

    task = uav_aoi_task(num_uavs=20, num_sensors=100)   # any Scenario setting
    config = ExperimentConfig.get_from_yaml()
    config.loggers, config.max_n_frames = ["csv"], 3000 * 40   # 3000 episodes of 40 slots
    Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
               model_config=MlpConfig.get_from_yaml(), seed=0, config=config).run()

Observation: the learners' sensor-centric vector (13 J + 9 floats per UAV, rl/sensor_obs.py);
reward: each UAV's difference reward (its exact one-slot counterfactual), as our learner's;
the global state (UAV positions, ages, t) is the ``state`` entry for centralised critics.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from benchmarl.algorithms import IppoConfig, MappoConfig
from benchmarl.environments.common import TaskClass
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.experiment.callback import Callback
from benchmarl.models.mlp import MlpConfig
from tensordict import TensorDict
from torchrl.data import Composite
from torchrl.envs import EnvBase
from torchrl.envs.libs.pettingzoo import PettingZooWrapper

from mfg.runs.config import from_mapping, to_mapping
from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.env import parallel_env
from rl.methods import BENCHMARL_ALGOS
from rl.sensor_obs import sensor_observation
from rl.train_config import PPOConfig

POLICY_FILE = "benchmarl_policy.pt"
GROUP = "uav"  # TorchRL groups our agents uav_0 ... uav_{I-1} under this key
ALGORITHMS = {"mappo": MappoConfig, "ippo": IppoConfig}
BATCHES = ("default", "matched")


class UAVAoITask(TaskClass):
    """The discrete variant of our task as a BenchMARL task; ``config`` holds Scenario settings
    and ``reward`` ('difference' or 'team')."""

    def _scenario(self) -> Scenario:
        settings = {k: v for k, v in self.config.items() if k != "reward"}
        return from_mapping(Scenario, settings)

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device) -> Callable[[], EnvBase]:
        """A constructor of the TorchRL env: one episode per env (BenchMARL batches them
        itself, so ``num_envs`` is not used) with discrete actions only."""
        scenario, reward = self._scenario(), self.config.get("reward", "difference")

        def make() -> EnvBase:
            env = parallel_env(copy.deepcopy(scenario), observation="sensor", reward=reward,
                               action="sensor")
            return PettingZooWrapper(env=env, categorical_actions=True, return_state=True,
                                     use_mask=False, seed=seed, device=device)
        return make

    def supports_continuous_actions(self) -> bool:
        """No: the variant's action is the sensor choice."""
        return False

    def supports_discrete_actions(self) -> bool:
        """Yes: one ``Categorical(J)`` action per UAV."""
        return True

    def has_render(self, env: EnvBase) -> bool:
        """No rendering (the commands write the figures)."""
        return False

    def max_steps(self, env: EnvBase) -> int:
        """An episode's slots: the longest evaluation rollout."""
        return self._scenario().episode_slots

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        """TorchRL's grouping of the agents (one group, :data:`GROUP`)."""
        return env.group_map

    def _only(self, env: EnvBase, key: str) -> Composite | None:
        spec = env.observation_spec.clone()
        for group in self.group_map(env):
            for k in list(spec[group].keys()):
                if k != key:
                    del spec[group][k]
        if "state" in spec.keys():
            del spec["state"]
        return spec

    def observation_spec(self, env: EnvBase) -> Composite:
        """Each UAV's sensor-centric observation, nothing else."""
        return self._only(env, "observation")

    def info_spec(self, env: EnvBase) -> Composite | None:
        """Each UAV's info (the ages, the cost c(t), clipped actions)."""
        return self._only(env, "info")

    def state_spec(self, env: EnvBase) -> Composite | None:
        """The global state for centralised critics (positions, ages, t)."""
        return Composite({"state": env.observation_spec["state"].clone()})

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        """No action masks: every sensor can be polled."""
        return None

    def action_spec(self, env: EnvBase) -> Composite:
        """The env's action spec as it is."""
        return env.full_action_spec

    @staticmethod
    def env_name() -> str:
        """The environment's name in BenchMARL's folders and logs."""
        return "mfaoi"


def uav_aoi_task(scenario: Scenario | None = None, reward: str = "difference",
                 **settings: Any) -> UAVAoITask:
    """The BenchMARL task for a scenario (``Scenario`` or its settings as keywords)."""
    base = {} if scenario is None else to_mapping(scenario)
    full = to_mapping(from_mapping(Scenario, {**base, **settings}))
    return UAVAoITask(name="UAV_AOI", config={**full, "reward": reward})


class _TrainingCurve(Callback):
    """One row per collected batch: episodes so far and the swarm's average AoI in it."""

    def __init__(self, slots: int) -> None:
        super().__init__()
        self.slots, self.rows, self.frames, self.start = slots, [], 0, time.perf_counter()

    def on_batch_collected(self, batch: TensorDict) -> None:
        cost = batch["next", GROUP, "info", "cost"]  # (…, I): c(t) after each slot
        self.frames += int(cost.shape[:-1].numel())
        self.rows.append({"episode": self.frames // self.slots,
                          "avg_aoi": float(cost.float().mean()),
                          "seconds": time.perf_counter() - self.start})


class BenchMARLPolicy:
    """A BenchMARL actor as our ``Policy``: each slot it sees what the env would give it (the
    sensor-centric observation of every UAV) and polls its most likely sensor (BenchMARL
    evaluates deterministically by default) or, with ``deterministic=False``, samples one from
    our policy stream. Motion is the variant's rule (wrap it in rl.discrete_task.FixedMotion)."""

    def __init__(self, actor: Any, name: str, deterministic: bool = True) -> None:
        self.actor, self.name, self.deterministic = actor, name, deterministic

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Keep the policy stream (used only when sampling)."""
        self.rng = rng

    @torch.no_grad()
    def logits(self, core: SwarmCore) -> np.ndarray:
        """(B, I, J) actor logits on each UAV's sensor-centric observation."""
        obs = torch.as_tensor(sensor_observation(core), dtype=torch.float32)  # (B, I, D)
        td = TensorDict({GROUP: TensorDict({"observation": obs},
                                           batch_size=obs.shape[:2])}, batch_size=obs.shape[:1])
        return self.actor(td)[GROUP, "logits"].numpy()

    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """This slot's (heading, speed, sensor): zero motion, the actor's sensor."""
        logits = self.logits(core)
        if not self.deterministic:  # Gumbel-max: a categorical sample from our own stream
            logits = logits + self.rng.gumbel(size=logits.shape)
        sensor = logits.argmax(axis=-1)
        zeros = np.zeros(sensor.shape)
        return zeros, zeros.copy(), sensor


@dataclass(frozen=True)
class OnPolicyBatch:
    """How an on-policy BenchMARL run spends its experience. A frame is one slot of the swarm
    (one env step, every UAV's transition in it: TorchRL counts the env's batch, not the
    agents), so an episode is ``episode_slots`` frames whatever I and J are."""

    frames_per_batch: int  # frames collected per iteration (then trained on, then dropped)
    n_envs: int  # episodes stepped side by side while collecting
    epochs: int  # passes over each collection (BenchMARL's on_policy_n_minibatch_iters)
    minibatch_size: int  # frames of one gradient step

    def steps_per_collection(self) -> int:
        """Gradient steps per collection: BenchMARL's loop, epochs x ceil(frames / minibatch)."""
        return self.epochs * -(-self.frames_per_batch // self.minibatch_size)

    def per_episode(self, episode_slots: int) -> tuple[float, float]:
        """(collections, gradient steps) per episode of experience."""
        collections = episode_slots / self.frames_per_batch
        return collections, collections * self.steps_per_collection()


def matched_batch(scenario: Scenario, ppo: PPOConfig | None = None) -> OnPolicyBatch:
    """BenchMARL's on-policy batch that spends an episode as our MF-HPPO does (``ppo``: its
    config, the defaults if None): one collection of ``num_envs`` whole episodes (``num_envs``
    envs, so no episode is cut between collections), ``epochs`` passes, and minibatches of
    ceil(sequences / num_minibatches) sequences of ``seq_len`` slots, as ``torch.chunk`` cuts
    ours, so the steps per pass are equal too. Ours may stop an update early (``target_kl``);
    BenchMARL's PPO never does, so ours are at most as many. A config that does not fit the
    scenario is refused (``UserInputError`` naming the field)."""
    cfg = ppo or PPOConfig()
    slots = scenario.episode_slots
    cfg.check_scenario(slots)  # seq_len divides the episode, minibatches <= sequences
    seq = cfg.sequence_length(slots)
    sequences = slots // seq * cfg.num_envs
    return OnPolicyBatch(frames_per_batch=cfg.num_envs * slots, n_envs=cfg.num_envs,
                         epochs=cfg.epochs,
                         minibatch_size=math.ceil(sequences / cfg.num_minibatches) * seq)


def experiment_config(episodes: int, slots: int, folder: Path,
                      batch: OnPolicyBatch | None = None) -> ExperimentConfig:
    """BenchMARL's default experiment, with only the plumbing changed: our episode budget, CPU,
    no video or wandb, and no evaluation of its own (ours scores the policy); with ``batch``
    its on-policy batch too (frames per collection, envs, epochs, minibatch size)."""
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_frames = episodes * slots
    cfg.loggers, cfg.render, cfg.evaluation, cfg.create_json = ["csv"], False, False, False
    cfg.save_folder, cfg.checkpoint_at_end = str(folder), False
    if batch is not None:
        cfg.on_policy_collected_frames_per_batch = batch.frames_per_batch
        cfg.on_policy_n_envs_per_worker = batch.n_envs
        cfg.on_policy_n_minibatch_iters = batch.epochs
        cfg.on_policy_minibatch_size = batch.minibatch_size
    return cfg


def run_batch(algo: str, scenario: Scenario, ppo: PPOConfig | None = None
              ) -> tuple[type, OnPolicyBatch | None]:
    """The BenchMARL algorithm of a run name (:data:`rl.methods.BENCHMARL_ALGOS`) and its
    on-policy batch (None: BenchMARL's default)."""
    if algo not in BENCHMARL_ALGOS:
        raise ValueError(f"algo = {algo!r}: expected one of {tuple(BENCHMARL_ALGOS)}")
    algorithm, batch = BENCHMARL_ALGOS[algo]
    if algorithm not in ALGORITHMS or batch not in BATCHES:
        raise ValueError(f"BENCHMARL_ALGOS[{algo!r}] = {(algorithm, batch)!r}: expected an"
                         f" algorithm of {tuple(ALGORITHMS)} and a batch of {BATCHES}")
    return ALGORITHMS[algorithm], (matched_batch(scenario, ppo) if batch == "matched" else None)


def build_experiment(algo: str, scenario: Scenario, episodes: int, seed: int, folder: Path,
                     callbacks: list[Callback] | None = None, ppo: PPOConfig | None = None
                     ) -> Experiment:
    """BenchMARL's ``algo`` (a run name of :data:`rl.methods.BENCHMARL_ALGOS`: mappo or ippo at
    the default or the matched batch, the latter matched to ``ppo``) with its default
    algorithm and MLP settings on the discrete variant of ``scenario`` (budget:
    ``episodes``)."""
    algorithm, batch = run_batch(algo, scenario, ppo)
    torch.manual_seed(seed)
    folder.mkdir(parents=True, exist_ok=True)  # BenchMARL writes its logs there
    return Experiment(task=uav_aoi_task(scenario),
                      algorithm_config=algorithm.get_from_yaml(),
                      model_config=MlpConfig.get_from_yaml(),
                      critic_model_config=MlpConfig.get_from_yaml(), seed=seed,
                      config=experiment_config(episodes, scenario.episode_slots, folder, batch),
                      callbacks=callbacks or [])


def train_benchmarl(algo: str, scenario: Scenario, episodes: int, seed: int, folder: Path,
                    ppo: PPOConfig | None = None
                    ) -> tuple[BenchMARLPolicy, list[dict[str, Any]]]:
    """Train BenchMARL's ``algo`` on the discrete variant of ``scenario`` for about
    ``episodes`` episodes (whole collected batches; a matched run's batch from ``ppo``); save
    the actor's weights as ``folder/benchmarl_policy.pt`` and return it as our Policy with the
    training curve."""
    curve = _TrainingCurve(scenario.episode_slots)
    experiment = build_experiment(algo, scenario, episodes, seed, folder, [curve], ppo)
    experiment.run()
    actor = experiment.policy
    torch.save(actor.state_dict(), folder / POLICY_FILE)
    return BenchMARLPolicy(actor, algo), curve.rows


def load_benchmarl(algo: str, scenario: Scenario, seed: int, weights: Path, folder: Path
                   ) -> BenchMARLPolicy:
    """A trained actor back from the weights :func:`train_benchmarl` saved (tensors only)."""
    experiment = build_experiment(algo, scenario, 1, seed, folder)
    experiment.policy.load_state_dict(torch.load(weights, weights_only=True))
    return BenchMARLPolicy(experiment.policy, algo)
