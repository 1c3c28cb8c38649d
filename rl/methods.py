"""The one registry of the swarm's methods: every heuristic, learner and the MFG controller by
name, with the settings table it reads and how to build it (:data:`METHODS`), and the variants
an experiment names (:data:`VARIANTS`: a registered method, or a BenchMARL algorithm, with a
preset, on the full task or its discrete variant, scored by its mode or a sample, and the
label of tables and figures).

``train-rl`` (:mod:`rl.cli`, :mod:`rl.train_run`), loading a trained policy
(:mod:`rl.learned`), the experiment files and the sweep (:mod:`compare.experiments`,
:mod:`compare.engine`), the report (:mod:`compare.pages.report_cli`,
:mod:`compare.pages.figures`) and the
multi-seed plans (:mod:`compare.seeds.plan`, :mod:`compare.seeds.cells`) all look methods up
here, so adding one is one entry in :data:`METHODS` and, for an experiment, one in
:data:`VARIANTS` (docs/architecture.md, "Where to change what").

The learners' trainers import torch, which takes seconds to load and which the heuristics do
not need: their factories below import it only when called.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from enum import Enum
from typing import Any

from mfg.solver_config import SolverConfig
from mfg.system.scenario import Scenario
from rl.dqn_config import DQNConfig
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
from rl.train_config import AUTO_GUIDE, PPO_ALGOS, PPOConfig


class Kind(Enum):
    """What running a method means: evaluate a fixed rule, train then evaluate, or solve the
    mean-field game and fly its feedback (``mfaoi-compare evaluate-mfg``)."""

    HEURISTIC = "heuristic"
    LEARNER = "learner"
    MFG = "mfg"
    BENCHMARL = "benchmarl"  # a BenchMARL algorithm on the discrete variant (rl.benchmarl_task)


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
    starts). Building and restoring also take the ``matching_weight`` of its assignment
    features (``heuristics.matching_weight``; ``policy.pt`` records it)."""

    name: str
    section: str
    config: type
    make_trainer: Callable[[Scenario, Any, int, str], Trainer]
    restore_policy: Callable[[str, Scenario, Mapping[str, Any], Mapping[str, Any], bool | None,
                              str], Policy]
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


def _ppo_trainer(scenario: Scenario, cfg: PPOConfig, episodes: int,  # noqa: ARG001
                 matching_weight: str) -> Trainer:
    from rl.mfhppo import PPOTrainer  # PPO's budget is the driver's loop alone
    return PPOTrainer(scenario, cfg, scenario.seed, matching_weight)


def _ppo_policy(name: str, scenario: Scenario, config: Mapping[str, Any],
                weights: Mapping[str, Any], deterministic: bool | None,
                matching_weight: str) -> Policy:
    from rl.ppo_policy import restore_policy
    return restore_policy(name, scenario, config, weights, deterministic, matching_weight)


def _dqn_trainer(scenario: Scenario, cfg: DQNConfig, episodes: int,
                 matching_weight: str) -> Trainer:
    from rl.madqn import DQNTrainer  # epsilon decays over the episode budget
    return DQNTrainer(scenario, cfg, scenario.seed, episodes, matching_weight)


def _dqn_policy(name: str, scenario: Scenario, config: Mapping[str, Any],
                weights: Mapping[str, Any], deterministic: bool | None,
                matching_weight: str) -> Policy:
    from rl.madqn import restore_policy
    return restore_policy(name, scenario, config, weights, deterministic, matching_weight)


def _ppo_check_scenario(cfg: PPOConfig, scenario: Scenario) -> None:
    """The horizon fits the config, and a guide's solution (``ppo.guide``) loads and was solved
    for this scenario: checked before train-rl writes any file."""
    cfg.check_scenario(scenario.episode_slots)
    from rl.guide import load_guide  # reads the solution file only when a guide is set
    if cfg.guide == AUTO_GUIDE:  # a solution named for the teacher search must fit too
        if cfg.guide_solution:
            load_guide(replace(cfg, guide="warm", guide_teacher="mfg"), scenario)
        return
    load_guide(cfg, scenario)


def _ppo(name: str) -> Learner:
    return Learner(name, "ppo", PPOConfig, _ppo_trainer, _ppo_policy, ppo_bytes,
                   fixed=PPO_ALGOS[name], presets=True, check_scenario=_ppo_check_scenario)


METHODS: dict[str, Method] = {m.name: m for m in (
    Heuristic("rstd", lambda cfg: RSTD()),
    Heuristic("namas", lambda cfg: NAMAS(cfg.namas_radius)),
    Heuristic("greedy", lambda cfg: Greedy(cfg.greedy_speed_levels, cfg.sequential_weight)),
    Heuristic("circular", lambda cfg: Circular(cfg.circle_radius_frac, cfg.circle_speed_frac,
                                               cfg.sequential_weight)),
    Heuristic("announce", lambda cfg: Announce(cfg.announce_rounds, cfg.announce_speed_frac,
                                               cfg.matching_weight)),
    Heuristic("matching", lambda cfg: Matching(cfg.matching_speed_frac,
                                               weight=cfg.matching_weight,
                                               link_tolerance=cfg.link_tolerance,
                                               sparse_pairs=cfg.sparse_pairs)),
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


def learner(name: str | Learner) -> Learner:
    """The learner of that name (``KeyError`` naming the learners otherwise); given the entry
    itself (a caller that looked it up once passes it on), that entry."""
    if isinstance(name, Learner):
        return name
    method = METHODS.get(name)
    if not isinstance(method, Learner):
        raise KeyError(f"unknown learner {name!r}: expected one of {', '.join(LEARNERS)}")
    return method


def learner_tables() -> dict[str, type]:
    """Every learner's config table by name (``ppo``, ``madqn``: learners share one), its
    config class: the tables a run of another method reads only to refuse by name."""
    return {m.section: m.config for m in METHODS.values() if isinstance(m, Learner)}


def learners_of(section: str) -> list[str]:
    """The learners whose config table is ``section``."""
    return [m.name for m in METHODS.values() if isinstance(m, Learner) and m.section == section]


def make_heuristic(name: str, cfg: HeuristicConfig | None = None) -> Policy:
    """The heuristic policy of that name with its parameters from ``cfg`` (defaults if None)."""
    method = METHODS.get(name)
    if not isinstance(method, Heuristic):
        raise ValueError(f"unknown heuristic {name!r}: expected one of {', '.join(HEURISTICS)}")
    return method.build(cfg or HeuristicConfig())


# BenchMARL's algorithms on the discrete variant (the benchmarl extra): no ``train-rl`` method
# (no settings table of ours), only variants of experiments. Each run name is an algorithm at a
# batch: BenchMARL's default experiment, or ``matched`` (its collections, epochs and minibatch
# steps per episode set to our MF-HPPO's on the same scenario, rl.benchmarl_task.matched_batch;
# everything else at BenchMARL's defaults). A sampled variant reads the actor of the mode-scored
# variant with the same ``algo``, so a different training must be a different name here.
BENCHMARL_ALGOS: dict[str, tuple[str, str]] = {
    "mappo": ("mappo", "default"), "ippo": ("ippo", "default"),
    "mappo-matched": ("mappo", "matched"), "ippo-matched": ("ippo", "matched")}


@dataclass(frozen=True)
class Variant:
    """A swarm method as an experiment names it: ``algo`` (a key of :data:`METHODS` or of
    :data:`BENCHMARL_ALGOS`) with a learner's ``preset``, on the discrete variant or not
    (``discrete``: sensor choice only, motion by the hovering rule, :mod:`rl.discrete_task`),
    scored by a sample of its actor instead of the mode (``sampled``, BenchMARL only) and the
    ``label`` of tables and figures."""

    name: str
    algo: str
    kind: Kind
    label: str
    preset: str = "default"
    discrete: bool = False
    sampled: bool = False

    @property
    def trains(self) -> bool:
        """Whether running it trains something (a learner of ours or BenchMARL's): it has a
        training budget, curves and a worker of its own."""
        return self.kind in (Kind.LEARNER, Kind.BENCHMARL)


def _variant(name: str, algo: str, label: str, **options: Any) -> Variant:
    kind = Kind.BENCHMARL if algo in BENCHMARL_ALGOS else METHODS[algo].kind
    return Variant(name, algo, kind, label, **options)


VARIANTS: dict[str, Variant] = {v.name: v for v in (
    _variant("rstd", "rstd", "RSTD (random)"),
    _variant("namas", "namas", "NAMAS"),
    _variant("circular", "circular", "circular max-weight"),
    _variant("greedy", "greedy", "greedy max-weight"),
    _variant("matching", "matching", "max-weight assignment"),
    _variant("mfg", "mfg", "MFG controller"),
    _variant("mfhppo", "mfhppo", "MF-HPPO (default)"),
    _variant("mfhppo-announce", "mfhppo", "MF-HPPO (announce, 4 rounds)", preset="announce"),
    _variant("madqn", "madqn", "MADQN"),
    _variant("mfhppo-nolstm", "mfhppo-nolstm", "MF-HPPO without LSTM"),
    # the discrete variant: sensor choice only, every UAV hovers
    _variant("rstd-hover", "rstd", "random sensor, hovering", discrete=True),
    _variant("greedy-hover", "greedy", "greedy, hovering", discrete=True),
    _variant("mfhppo-hover", "mfhppo", "MF-HPPO on the discrete variant", discrete=True),
    _variant("mappo", "mappo", "BenchMARL MAPPO (defaults)", discrete=True),
    _variant("ippo", "ippo", "BenchMARL IPPO (defaults)", discrete=True),
    # the same trained actors (read back, not retrained) scored by a sample instead of the
    # mode that BenchMARL's evaluation uses by default
    _variant("mappo-sampled", "mappo", "BenchMARL MAPPO, sampled", discrete=True,
             sampled=True),
    _variant("ippo-sampled", "ippo", "BenchMARL IPPO, sampled", discrete=True, sampled=True),
    # at our learner's updates per episode (collections, epochs, minibatch steps), not
    # BenchMARL's 6000-frame batch (one collection per 150 episodes at the paper's scale)
    _variant("mappo-matched", "mappo-matched", "BenchMARL MAPPO (our updates per episode)",
             discrete=True),
    _variant("ippo-matched", "ippo-matched", "BenchMARL IPPO (our updates per episode)",
             discrete=True),
    _variant("mappo-matched-sampled", "mappo-matched",
             "BenchMARL MAPPO, sampled (our updates per episode)", discrete=True, sampled=True),
    _variant("ippo-matched-sampled", "ippo-matched",
             "BenchMARL IPPO, sampled (our updates per episode)", discrete=True, sampled=True),
    # every other registered method at its defaults: an experiment can name any of METHODS
    _variant("announce", "announce", "announce-and-revise"),
    _variant("ppo", "ppo", "PPO (no LSTM, no mean field)"),
)}


def variant(name: str) -> Variant:
    """The variant of that name (``KeyError`` naming the variants otherwise)."""
    if name not in VARIANTS:
        raise KeyError(f"unknown method {name!r}: expected one of {', '.join(VARIANTS)}")
    return VARIANTS[name]
