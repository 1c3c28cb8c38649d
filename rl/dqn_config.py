"""MADQN's training config (paper §VI-B): one frozen dataclass, every field a
:func:`mfg.runs.config.setting` (its doc is the ``--help`` text). The PPO learners' config,
the presets and the resolution order are :mod:`rl.train_config`."""

from __future__ import annotations

from dataclasses import dataclass

from mfg.runs.config import Validated, setting
from rl.train_config import ARCHITECTURES, REWARD_DOC, REWARDS


@dataclass(frozen=True)
class DQNConfig(Validated):
    """MADQN (paper §VI-B): each UAV a DQN choosing its sensor, flying circular trajectories."""

    arch: str = setting("sensor", "Q-network: 'sensor' = per-sensor features, a shared"
                        " permutation-equivariant encoder and a sensor-scoring Q head, one"
                        " network for every UAV (rl/madqn.py SensorQNet); 'flat' = the paper's"
                        " literal per-agent Q-networks over own position, all ages and t/T"
                        " with J unrelated outputs.", choices=ARCHITECTURES,
                        source="ours (docs/rl.md)")
    candidates: int = setting(0, "Large swarms: each UAV sees and scores only its K best"
                              " sensors in reach (rl/sensor_topk.py); 0 = every sensor.", lo=0,
                              hi=100000, source="ours (docs/performance.md)")
    reward: str = setting("difference", REWARD_DOC,
                          choices=REWARDS, source="ours (docs/rl.md)")
    double: bool = setting(True, "Double DQN: the online network picks the next sensor, the"
                           " target network values it.", source="van Hasselt et al. 2016")
    encoder: int = setting(16, "Width of the per-sensor encoder and scoring head (arch ="
                           " sensor).", lo=1, hi=4096, source="ours (as the PPO default)")
    hidden: int = setting(64, "Width of the Q-network's hidden layers (arch = sensor: the UAV"
                          " state after pooling).", lo=1, hi=65536,
                          source="ours (as the PPO default; paper: 256)")
    layers: int = setting(2, "Hidden layers of the Q-network.", lo=1, hi=16,
                          source="paper Table II")
    lr: float = setting(1e-3, "Adam learning rate.", lo=0.0, lo_open=True, hi=1.0,
                        source="ours, measured (docs/rl.md: 8.22 s against 3e-4's 8.55 s at"
                        " I = 20, J = 100, 800 episodes, with target_update 50 against 100;"
                        " 9-feature observation)")
    gamma: float = setting(0.9, "Discount factor.", lo=0.0, hi=1.0, source="ours")
    buffer_size: int = setting(5000, "Replay buffer capacity, slots (each holds all UAVs'"
                               " transitions; observations stored as float16: 403 MB at I = 20,"
                               " J = 100 with arch = sensor).", lo=1, hi=10**8,
                               source="ours, measured")
    batch_size: int = setting(128, "Replay minibatch, slots.", lo=1, hi=10**6, source="ours")
    learning_starts: int = setting(1000, "Slots stored before learning begins.", lo=0,
                                   hi=10**8, source="ours")
    train_every: int = setting(2, "Slots (of one parallel batch step) between gradient steps"
                               " (1 = one step per slot, the setting before issue 22's cost"
                               " work).", lo=1, hi=10**6,
                               source="ours, measured (docs/rl.md 'Speed': 2 against 1 at"
                               " I = 20, J = 100, 400 episodes, seeds 0 and 1, paired on the"
                               " same evaluation episodes: -0.4% and -0.2% AoI at half the"
                               " gradient steps; 4 gave +0.3% and +1.2%)")
    target_update: int = setting(50, "Gradient steps between target-network copies.", lo=1,
                                 hi=10**8, source="ours, measured (with lr, above)")
    eps_start: float = setting(1.0, "Initial epsilon of epsilon-greedy.", lo=0.0, hi=1.0,
                               source="ours")
    eps_end: float = setting(0.05, "Final epsilon.", lo=0.0, hi=1.0, source="ours")
    eps_fraction: float = setting(0.5, "Share of the episodes over which epsilon decays.",
                                  lo=0.0, lo_open=True, hi=1.0, source="ours")
    max_grad_norm: float = setting(10.0, "Gradient-norm clip, per agent.", lo=0.0,
                                   lo_open=True, hi=1e6, source="ours")
    num_envs: int = setting(16, "Episodes simulated in parallel.", lo=1, hi=100000,
                            source="ours")
    update_pairs: int = setting(2**17, "Largest number of (UAV, sensor) pairs of one pass of"
                                " the shared Q-network in a gradient step (arch = sensor):"
                                " the replay minibatch is split over groups of UAVs and the"
                                " gradients added. Changes the speed only.", lo=1, hi=10**9,
                                source="ours, measured (docs/rl.md)")
    circle_radius_frac: float = setting(0.35, "Circular motion radius, fraction of a cell.",
                                        lo=0.0, hi=0.5, source="rl.heuristics")
    circle_speed_frac: float = setting(0.5, "Circular cruise speed, fraction of v_max.", lo=0.0,
                                       hi=1.0, source="rl.heuristics")
