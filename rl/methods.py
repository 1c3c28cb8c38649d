"""The one registry of the swarm's methods: every heuristic, learner and the MFG controller by
name, with the settings table it reads and how to build it.

``train-rl`` (:mod:`rl.cli`, :mod:`rl.train_run`), loading a trained policy
(:mod:`rl.learned`), the experiment files and the sweep (:mod:`compare.experiments`,
:mod:`compare.sweep`) and the report (:mod:`compare.report`, :mod:`compare.figures`) all look
methods up here, so adding one is one entry in :data:`METHODS` (README, "Where to change what").

The learners' trainers import torch, which takes seconds to load and which the heuristics do
not need: their factories below import it only when called.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

from mfg.solver_config import SolverConfig
from mfg.system.scenario import Scenario
from rl.heuristics import (
    NAMAS,
    RSTD,
    Announce,
    Circular,
    Greedy,
    HeuristicConfig,
    Matching,
)
from rl.memory import dqn_bytes, ppo_bytes
from rl.policy import Policy, Trainer
from rl.train_config import PPO_ALGOS, DQNConfig, PPOConfig


class Kind(Enum):
    """What running a method means: evaluate a fixed rule, train then evaluate, or solve the
    mean-field game and fly its feedback (``mfaoi-compare evaluate-mfg``)."""

    HEURISTIC = "heuristic"
    LEARNER = "learner"
    MFG = "mfg"


@dataclass(frozen=True)
class Heuristic:
    """A non-learning controller built from the ``[heuristics]`` table."""

    name: str
    build: Callable[[HeuristicConfig], Policy]
    kind: Kind = Kind.HEURISTIC
    section: str = "heuristics"
    config: type = HeuristicConfig


@dataclass(frozen=True)
class Learner:
    """A learner trained by ``train-rl``: its settings table (``section``, a dataclass
    ``config``), the switches of that table it fixes (``fixed``, e.g. ``use_lstm`` for the PPO
    variants), whether it takes ``--preset``, how to build its trainer and to restore its
    policy from ``policy.pt``, and how much memory its training needs (checked before it
    starts)."""

    name: str
    section: str
    config: type
    make_trainer: Callable[[Scenario, Any, int], Trainer]
    restore_policy: Callable[[str, Scenario, Mapping[str, Any], Mapping[str, Any], bool | None],
                             Policy]
    memory_bytes: Callable[[Scenario, Any], float]  # peak training bytes (rl.memory)
    fixed: Mapping[str, Any] = field(default_factory=dict)
    presets: bool = False
    check_scenario: Callable[[Any, Scenario], None] | None = None
    kind: Kind = Kind.LEARNER


@dataclass(frozen=True)
class MFGController:
    """The mean-field equilibrium's feedback as a controller: ``solve-mfg`` with the
    ``[solver]`` table, then ``mfaoi-compare evaluate-mfg`` (:mod:`rl.mfg_policy`)."""

    name: str
    kind: Kind = Kind.MFG
    section: str = "solver"
    config: type = SolverConfig


Method = Heuristic | Learner | MFGController


def _ppo_trainer(scenario: Scenario, cfg: PPOConfig, episodes: int) -> Trainer:  # noqa: ARG001
    from rl.mfhppo import PPOTrainer  # PPO's budget is the driver's loop alone
    return PPOTrainer(scenario, cfg, scenario.seed)


def _ppo_policy(name: str, scenario: Scenario, config: Mapping[str, Any],
                weights: Mapping[str, Any], deterministic: bool | None) -> Policy:
    from rl.mfhppo import restore_policy
    return restore_policy(name, scenario, config, weights, deterministic)


def _dqn_trainer(scenario: Scenario, cfg: DQNConfig, episodes: int) -> Trainer:
    from rl.madqn import DQNTrainer  # epsilon decays over the episode budget
    return DQNTrainer(scenario, cfg, scenario.seed, episodes)


def _dqn_policy(name: str, scenario: Scenario, config: Mapping[str, Any],
                weights: Mapping[str, Any], deterministic: bool | None) -> Policy:
    from rl.madqn import restore_policy
    return restore_policy(name, scenario, config, weights, deterministic)


def _ppo_check_scenario(cfg: PPOConfig, scenario: Scenario) -> None:
    """The horizon fits the config, and a guide's solution (``ppo.guide``) loads and was solved
    for this scenario: checked before train-rl writes any file."""
    cfg.check_scenario(scenario.episode_slots)
    from rl.guide import load_guide  # reads the solution file only when a guide is set
    load_guide(cfg, scenario)


def _ppo(name: str) -> Learner:
    return Learner(name, "ppo", PPOConfig, _ppo_trainer, _ppo_policy, ppo_bytes,
                   fixed=PPO_ALGOS[name], presets=True, check_scenario=_ppo_check_scenario)


METHODS: dict[str, Method] = {m.name: m for m in (
    Heuristic("rstd", lambda cfg: RSTD()),
    Heuristic("namas", lambda cfg: NAMAS(cfg.namas_radius)),
    Heuristic("greedy", lambda cfg: Greedy(cfg.greedy_speed_levels)),
    Heuristic("circular", lambda cfg: Circular(cfg.circle_radius_frac, cfg.circle_speed_frac)),
    Heuristic("announce", lambda cfg: Announce(cfg.announce_rounds, cfg.announce_speed_frac)),
    Heuristic("matching", lambda cfg: Matching(cfg.matching_speed_frac)),
    *(_ppo(name) for name in PPO_ALGOS),
    Learner("madqn", "madqn", DQNConfig, _dqn_trainer, _dqn_policy, dqn_bytes),
    MFGController("mfg"),
)}


def names(kind: Kind) -> tuple[str, ...]:
    """The names of every method of one kind, in registry order."""
    return tuple(name for name, m in METHODS.items() if m.kind is kind)


HEURISTICS = names(Kind.HEURISTIC)
LEARNERS = names(Kind.LEARNER)
# The settings tables (``--set NAME.key``) and the methods that read each one.
SECTIONS: dict[str, type] = {m.section: m.config for m in METHODS.values()}
SECTION_METHODS: dict[str, tuple[str, ...]] = {
    section: tuple(name for name, m in METHODS.items() if m.section == section)
    for section in SECTIONS}


def learner(name: str) -> Learner:
    """The learner of that name (``KeyError`` naming the learners otherwise)."""
    method = METHODS.get(name)
    if not isinstance(method, Learner):
        raise KeyError(f"unknown learner {name!r}: expected one of {', '.join(LEARNERS)}")
    return method


def make_heuristic(name: str, cfg: HeuristicConfig | None = None) -> Policy:
    """The heuristic policy of that name with its parameters from ``cfg`` (defaults if None)."""
    method = METHODS.get(name)
    if not isinstance(method, Heuristic):
        raise ValueError(f"unknown heuristic {name!r}: expected one of {', '.join(HEURISTICS)}")
    return method.build(cfg or HeuristicConfig())
