"""Memory estimates checked before anything is allocated: a size the config ranges allow but
this machine cannot hold is refused with exit 2 and the estimate, instead of failing after
minutes (or swapping) on a huge allocation.

The estimates are deliberately rough upper bounds of the big arrays, not of every byte:

- the simulator: per slot, the (B, I, J) UAV-sensor distances and link probabilities, and
  the (B, I, J, 2) offsets, in float64 (about 6 such arrays alive at once);
- a PPO learner: its rollout, T x I x B observations of about ``OBS_PER_PAIR`` floats per
  UAV-sensor pair (per-sensor features) plus the hidden activations kept for the backward
  pass, and its parameters (one network per UAV unless shared), each with its gradient and
  Adam's two moments;
- MADQN: its replay buffer (observations and next observations of every UAV for
  ``buffer_size`` slots) and one Q-network (and target) per UAV.

``check_training_memory`` is what ``train-rl`` calls; the functions take the scenario and the
learner config, so a new learner keeps using them as long as its config has ``hidden``,
``layers`` and ``num_envs`` (and, for PPO, ``lstm_hidden`` and ``shared``).
"""

from __future__ import annotations

from typing import Any, Protocol

from mfg.runs.commandline import check_fits
from mfg.system.scenario import Scenario
from rl.sensor_obs import SENSOR_FEATURES


class Estimated(Protocol):
    """What the memory check needs of a registered learner (:class:`rl.methods.Learner`): its
    name and its training estimate. A protocol, because the registry imports this module."""

    name: str

    def memory_bytes(self, scenario: Scenario, cfg: Any) -> int:
        """Peak bytes of training ``scenario`` with the learner config ``cfg``."""
        ...

OBS_PER_PAIR = len(SENSOR_FEATURES)  # floats of per-sensor features per UAV-sensor pair
F32, F64 = 4, 8
SIM_ARRAYS = 6  # (B, I, J) float64 arrays alive at once in one slot of the simulator


def simulator_bytes(scenario: Scenario, batch: int, pairs_per_uav: int | None = None) -> float:
    """The simulator's per-slot arrays for ``batch`` episodes at once: every UAV-sensor pair,
    or ``pairs_per_uav`` per UAV where a policy works on neighbour lists (rl/neighbours.py)."""
    per_uav = scenario.num_sensors if pairs_per_uav is None else pairs_per_uav
    return SIM_ARRAYS * batch * scenario.num_uavs * per_uav * F64


def _mlp_params(inputs: int, hidden: int, layers: int, outputs: int) -> float:
    return inputs * hidden + (layers - 1) * hidden * hidden + hidden * outputs


def ppo_bytes(scenario: Scenario, cfg: Any) -> float:
    """Rollout, update activations, parameters (with gradient and Adam moments) of a PPO
    learner, and the simulator for its ``num_envs`` episodes."""
    sc = scenario
    i, t, b = sc.num_uavs, sc.episode_slots, cfg.num_envs
    j = getattr(cfg, "candidates", 0) or sc.num_sensors  # the rows each UAV observes
    h, layers = cfg.hidden, cfg.layers
    lstm = getattr(cfg, "lstm_hidden", 0) if getattr(cfg, "use_lstm", True) else 0
    obs = OBS_PER_PAIR * j + 16
    rollout = t * i * b * (obs + 4 * (h * layers + lstm)) * F32  # obs + activations
    if getattr(cfg, "arch", "flat") == "sensor":
        # the per-pair encoder and scoring head of one minibatch, kept for the backward pass
        # (about six tensors of the encoder's width per pair), twice for their gradients
        mb = max(1, b // getattr(cfg, "num_minibatches", 1))
        rollout += 2 * t * i * mb * j * (6 * cfg.encoder + OBS_PER_PAIR) * F32
    per_net = (_mlp_params(obs, h, layers, j + 4) + _mlp_params(obs + lstm, h, layers, 1)
               + 4 * (h + lstm + 1) * lstm)
    nets = 1 if getattr(cfg, "shared", False) else i
    params = 4 * nets * per_net * F32  # weights, gradients, Adam's two moments
    return rollout + params + simulator_bytes(sc, b)


def dqn_bytes(scenario: Scenario, cfg: Any) -> float:
    """Replay buffer, Q-networks (and targets, gradients, Adam) and the simulator of MADQN."""
    sc = scenario
    i, j = sc.num_uavs, sc.num_sensors
    obs = 2 + 2 * j + 1
    replay = cfg.buffer_size * i * (2 * obs + 3) * F32
    params = 5 * i * _mlp_params(obs, cfg.hidden, cfg.layers, j) * F32
    return replay + params + simulator_bytes(sc, cfg.num_envs)


def evaluation_bytes(scenario: Scenario, episodes: int, batch: int = 64,
                     pairs_per_uav: int | None = None) -> float:
    """An evaluation of ``episodes`` episodes in batches of ``batch``: the simulator of one
    batch, and what is kept of every episode (its cost per slot and clip count, float64 and
    int64, and the copy that joins the batches), which grows with ``episodes``."""
    kept = 2 * episodes * (scenario.episode_slots + 2) * 8
    return simulator_bytes(scenario, min(batch, episodes), pairs_per_uav) + kept


def check_training_memory(learner: Estimated, scenario: Scenario, cfg: Any,
                          eval_episodes: int = 64, limit: int | None = None) -> None:
    """Refuse a learner run (training, by the registry's estimate ``learner.memory_bytes``, then
    its evaluation of ``eval_episodes`` episodes in batches of 64) whose estimate exceeds this
    machine's memory (exit 2)."""
    need = max(learner.memory_bytes(scenario, cfg), evaluation_bytes(scenario, eval_episodes))
    check_fits(need, f"train-rl --algo {learner.name} (I = {scenario.num_uavs}, J ="
               f" {scenario.num_sensors}, num_envs = {cfg.num_envs}, hidden = {cfg.hidden},"
               f" {eval_episodes:,} evaluation episodes)",
               limit)


def check_evaluation_memory(scenario: Scenario, episodes: int, what: str,
                            batch: int = 64, limit: int | None = None,
                            pairs_per_uav: int | None = None) -> None:
    """Refuse an evaluation (episodes in batches of ``batch``; ``pairs_per_uav`` for a policy on
    neighbour lists) that cannot fit (exit 2)."""
    check_fits(evaluation_bytes(scenario, episodes, batch, pairs_per_uav),
               f"{what} (I = {scenario.num_uavs}, J = {scenario.num_sensors}, {episodes:,}"
               f" episodes, {min(batch, episodes)} at once)", limit)
