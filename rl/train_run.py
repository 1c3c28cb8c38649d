"""``train-rl``'s learner runs: resolve the config and train with checkpoints (resumable); the
command that evaluates the trained policy and writes the results folder is
:mod:`rl.train_command`.

:func:`run_training` is the one learner driver: ``train-rl`` and every experiment's cell
(:mod:`compare.seeds.cells`) train through it, on the full task or its discrete variant.

While it trains, the run lives in ``.<out>.training/`` beside ``--out`` (config, seed, versions,
``run.json``, ``metrics.csv``, ``checkpoint.pt``); ``--resume`` continues it from there; when
the evaluation is written the folder is renamed to ``--out`` in one step.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import torch

from mfg.runs.config import UserInputError, dumps_toml, load_with_sections, to_mapping
from mfg.runs.files import write_text
from mfg.runs.progress import say
from mfg.runs.results import (
    check_out_dir,
    check_out_path,
    read_json,
    remove_results_folder,
    write_json,
    write_provenance,
)
from mfg.system.scenario import Scenario
from rl.auto_guide import MFG_TEACHER_DIR, TEACHER_SEARCH_FILE, recorded_guide, settle_guide
from rl.checkpoint import save_checkpoint
from rl.discrete_task import discrete_trainer
from rl.heuristics import HeuristicConfig
from rl.indices import DEFAULT_WEIGHT
from rl.memory import check_training_memory
from rl.methods import Learner, learner, learner_tables
from rl.policy import Trainer
from rl.resume import checkpoint_episodes, run_record
from rl.train_config import AUTO_GUIDE, PAPER_EPISODES, preset_settings
from rl.training import CHECKPOINT, train


def work_dir(out: Path) -> Path:
    """Where a learner run of ``out`` trains: ``.NAME.training`` beside it."""
    return out.parent / f".{out.name}.training"


def resolve_learner(algo: str | Learner, preset: str, path: str | Path | None = None,
                    overrides: Sequence[str] = (), settings: Mapping[str, Any] | None = None
                    ) -> tuple[Scenario, Any, str]:
    """(scenario, learner config, ``heuristics.matching_weight``: its assignment features') of
    learner ``algo`` (its registry entry, or its name)
    from a TOML file, typed ``settings`` (an experiment cell's) and ``--set`` overrides:
    defaults -> preset -> the algorithm's fixed switches -> file -> settings -> ``--set``
    (:func:`mfg.runs.config.load_with_sections`). Another
    learner's table set to anything but its defaults is refused, as is a switch that
    contradicts ``--algo``."""
    method = learner(algo)
    algo = method.name
    if preset != "default" and not method.presets:
        raise UserInputError(f"--preset {preset} applies to the PPO learners only")
    others = {name: config for name, config in learner_tables().items()  # the other tables
              if name != method.section}
    sections = {"heuristics": HeuristicConfig, method.section: method.config, **others}
    base = preset_settings(method.config, preset, method.fixed)
    scenario, parts = load_with_sections(Scenario, sections, path, overrides,
                                         defaults={method.section: base}, settings=settings)
    for other, config in others.items():
        if parts[other] != config():
            raise UserInputError(f"[{other}] settings do not apply to --algo {algo}")
    cfg = parts[method.section]
    for key, value in method.fixed.items():
        if getattr(cfg, key) != value:
            raise UserInputError(f"{method.section}.{key} = {getattr(cfg, key)!r} contradicts"
                                 f" --algo {algo} (which sets {key} = {str(value).lower()})")
    if method.check_scenario is not None:
        method.check_scenario(cfg, scenario)
    return scenario, cfg, parts["heuristics"].matching_weight


def resolve_configs(algo: str | Learner, preset: str, path: str | Path | None = None,
                    overrides: Sequence[str] = (), settings: Mapping[str, Any] | None = None
                    ) -> tuple[Scenario, Any]:
    """(scenario, learner config) as :func:`resolve_learner` resolves them, for the drivers
    that train with the default assignment weight (experiment cells, benchmarks): another
    ``heuristics.matching_weight`` is refused there rather than dropped."""
    scenario, cfg, weight = resolve_learner(algo, preset, path, overrides, settings)
    if weight != DEFAULT_WEIGHT:
        raise UserInputError(f"heuristics.matching_weight = {weight!r} reaches a learner"
                             f" through train-rl only: here --algo {learner(algo).name} trains"
                             f" with the default, {DEFAULT_WEIGHT!r}")
    return scenario, cfg


def make_trainer(method: Learner | str, scenario: Scenario, cfg: Any, episodes: int,
                 discrete: bool = False, matching_weight: str = DEFAULT_WEIGHT) -> Trainer:
    """The registry's trainer of ``method`` (its entry, or its name) for this scenario,
    config, episode budget and assignment weight; on the discrete variant (sensor choice only,
    hovering, :mod:`rl.discrete_task`) if ``discrete``."""
    entry = learner(method)
    if discrete:
        return discrete_trainer(entry, scenario, cfg, episodes, matching_weight=matching_weight)
    return entry.make_trainer(scenario, cfg, episodes, matching_weight)


def save_policy(path: Path, algo: str, scenario: Scenario, cfg: Any, trainer: Trainer) -> None:
    """``policy.pt``: the algorithm, scenario, config and trained weights (plain data)."""
    save_checkpoint(path, {"algo": algo, "scenario": to_mapping(scenario),
                           "config": to_mapping(cfg), "weights": trainer.weights(),
                           "matching_weight": getattr(trainer, "matching_weight",
                                                      DEFAULT_WEIGHT)})


@dataclass(frozen=True)
class LearnerRun:
    """A learner run as resolved from the command line (fresh) or from its training folder
    (``--resume``): what to train (the registry's entry, looked up once where the run is
    resolved: every stage asks the run for it), for how long, and where."""

    method: Learner
    preset: str
    scenario: Scenario
    cfg: Any
    episodes: int
    eval_episodes: int
    out: Path
    work: Path
    resume: bool
    discrete: bool = False  # the discrete variant of the task (an experiment's ``-hover``)
    name: str = ""  # what the checkpoints record as the run's method (default: algo)
    prog: str = "train-rl"  # who says, when interrupted, where the checkpoint is
    resume_hint: str = "continue with --resume"
    matching_weight: str = DEFAULT_WEIGHT  # of its assignment features (heuristics table)

    @property
    def algo(self) -> str:
        """The learner's name (``--algo``)."""
        return self.method.name

    @property
    def settings(self) -> dict[str, Any]:
        """The run's resolved settings (:func:`run_config`): its ``config.toml``, and what its
        checkpoints record."""
        return run_config(self.method.section, self.scenario, self.cfg, self.matching_weight)

    @property
    def record_name(self) -> str:
        """The method name the checkpoints record (a resumed one must record the same)."""
        return self.name or self.algo


@dataclass(frozen=True)
class TrainOptions:
    """The options of a ``train-rl`` learner run (rl/cli.py builds them from its command
    line): what to train, from which settings, for how long, and where."""

    algo: str
    out: str | Path  # as given: "" is refused as empty, not taken for "."
    preset: str = "default"
    config: str | None = None  # --config FILE
    overrides: tuple[str, ...] = ()  # --set pairs
    seed: int | None = None
    train_episodes: int | None = None  # None: the paper's (fresh) or the run's (resumed)
    eval_episodes: int = 100
    checkpoint_every: int = 100
    resume: bool = False
    overwrite: bool = False
    progress: bool = True
    # typed settings by dotted key, under --set (an experiment cell's, as its file gives them)
    settings: tuple[tuple[str, Any], ...] = ()


def check_run_options(args: TrainOptions) -> None:
    """The counts of the command line (the --eval-episodes floor is rl.cli's, checked once)."""
    if args.checkpoint_every < 1:
        raise UserInputError(f"--checkpoint-every = {args.checkpoint_every} is out of range:"
                             " allowed [1, inf]")
    if args.train_episodes is not None and args.train_episodes < 1:
        raise UserInputError(f"--train-episodes = {args.train_episodes} is out of range:"
                             " allowed [1, inf]")


def resolve_resumed(args: TrainOptions, out: Path, work: Path) -> LearnerRun:
    """The interrupted run of ``--out``, with its own config (``--train-episodes`` may extend
    it)."""
    if out.exists():
        raise UserInputError(f"--out {str(out)!r} already holds a finished run: nothing to"
                             " resume")
    check_out_path(out)  # a name it could not install at the end is refused now, not then
    if not (work / CHECKPOINT).is_file():
        before = (" stopped before its first checkpoint: run it again without --resume"
                  if work.is_dir() else "")
        raise UserInputError(f"no interrupted run to resume at {str(work)!r}{before}")
    if (args.config or args.overrides or args.settings or args.seed is not None
            or args.preset != "default"):
        raise UserInputError("--resume continues with the run's own config: drop --config,"
                             " --set, --seed and --preset")
    run = read_json(work / "run.json", "run file", ("algo", "episodes", "eval_episodes"))
    if run["algo"] != args.algo:
        raise UserInputError(f"the run at {str(work)!r} trains {run['algo']}, not"
                             f" {args.algo}")
    entry = learner(args.algo)
    scenario, cfg, weight = resolve_learner(entry, "default", work / "config.toml")
    episodes = args.train_episodes if args.train_episodes is not None else run["episodes"]
    # the preset the run started with (--preset is refused on resume): its label in the results
    preset = run.get("preset", "default")
    resumed = LearnerRun(entry, preset, scenario, cfg, episodes, run["eval_episodes"],
                         out, work, resume=True, matching_weight=weight)
    if args.train_episodes is not None and episodes < (done := trained_episodes(resumed)):
        # fewer than trained: it ends with what it has (a run started too long is ended so)
        print(f"{resumed.prog}: note: the interrupted run has trained {done} episodes, more"
              f" than --train-episodes {episodes}: it ends there and is evaluated",
              file=sys.stderr)
        resumed = replace(resumed, episodes=done)
    check_training_memory(resumed.method, scenario, cfg, resumed.eval_episodes)
    return resumed


def trained_episodes(run: LearnerRun) -> int:
    """The episodes ``run``'s checkpoint has trained (it must be the run's own)."""
    return checkpoint_episodes(run.work / CHECKPOINT, run_record(run.record_name, run.settings))


def resolve_fresh(args: TrainOptions, out: Path, work: Path) -> LearnerRun:
    """A new run from --config, --set, --seed and --preset; checked before any file."""
    check_out_dir(out, args.overwrite)
    # a run stopped before its first checkpoint left nothing to resume: it starts again
    # (start_work_dir replaces its folder); one with a checkpoint is continued or replaced
    if (work / CHECKPOINT).exists() and not args.overwrite:
        raise UserInputError(f"an interrupted run of --out {str(out)!r} exists: continue it"
                             " with --resume or start again with --overwrite")
    seed = [] if args.seed is None else [f"seed={args.seed}"]  # --seed wins over --set seed
    entry = learner(args.algo)
    scenario, cfg, weight = resolve_learner(entry, args.preset, args.config,
                                            [*args.overrides, *seed], dict(args.settings))
    episodes = args.train_episodes if args.train_episodes is not None else PAPER_EPISODES
    fresh = LearnerRun(entry, args.preset, scenario, cfg, episodes, args.eval_episodes,
                       out, work, resume=False, matching_weight=weight)
    check_training_memory(fresh.method, scenario, cfg, args.eval_episodes)  # before any file
    return fresh


def run_config(section: str, scenario: Scenario, cfg: Any,
               matching_weight: str = DEFAULT_WEIGHT) -> dict[str, Any]:
    """A learner run's resolved settings: its ``config.toml``, and what its checkpoints record
    (a resumed checkpoint must record the same, :mod:`rl.resume`); ``[heuristics]`` only when
    its assignment weight is not the default (so the records of runs before the weights still
    match)."""
    weight = ({} if matching_weight == DEFAULT_WEIGHT else
              {"heuristics": {"matching_weight": matching_weight}})
    return {**to_mapping(scenario), section: to_mapping(cfg), **weight}


def start_work_dir(run: LearnerRun) -> None:
    """A fresh training folder: provenance (resolved config, seed, versions) and run.json."""
    remove_results_folder(run.work)  # only a folder this tool wrote
    write_provenance(run.work, run.settings, run.scenario.seed)
    write_json(run.work / "run.json", {"algo": run.algo, "preset": run.preset,
                                       "episodes": run.episodes,
                                       "eval_episodes": run.eval_episodes})


def note_resumed(run: LearnerRun) -> None:
    """Record a resumed run's command in its training folder (``command.json``'s
    ``resumed``: every ``--resume`` command line, in order) and the episodes it now trains
    to (``run.json``, which ``--train-episodes`` may extend), so that the finished folder
    says what made it."""
    command = read_json(run.work / "command.json", "command file") \
        if (run.work / "command.json").is_file() else {}
    resumed = [*command.get("resumed", []), list(sys.argv)]
    write_json(run.work / "command.json", {**command, "resumed": resumed})
    record = read_json(run.work / "run.json", "run file")
    if record.get("episodes") != run.episodes:
        write_json(run.work / "run.json", {**record, "episodes": run.episodes})


def settle_teacher(run: LearnerRun) -> LearnerRun:
    """A run's ``ppo.guide = auto`` settled on its own episodes (rl/auto_guide.py): the
    choice replaces it in the run's ``config.toml`` (train-rl's ``--resume`` reads it), the
    scores go to ``teacher_search.json``, an equilibrium solved for it to ``teacher_mfg/``;
    a run whose folder holds that record already (an experiment cell resumed) takes its
    choice and searches nothing."""
    if getattr(run.cfg, "guide", None) != AUTO_GUIDE or run.discrete:
        return run
    recorded = recorded_guide(run.cfg, run.work)
    if recorded is not None:
        return replace(run, cfg=recorded)
    cfg, found = settle_guide(run.scenario, run.cfg, run.scenario.seed,
                              run.work / MFG_TEACHER_DIR, lambda text: say(run.prog, text))
    if (run.work / "config.toml").is_file():  # train-rl's (an experiment cell has its own)
        write_text(run.work / "config.toml", dumps_toml(replace(run, cfg=cfg).settings))
    write_json(run.work / TEACHER_SEARCH_FILE, found.as_dict())
    return replace(run, cfg=cfg)


def keep_freed_memory() -> bool:
    """Have glibc's malloc keep freed memory for reuse instead of returning it to the system
    after every large temporary (each slot's observation, each minibatch's activations):
    otherwise every one of them is mapped and page-faulted afresh. Measured on a 96-episode
    MADQN run (I = 20, J = 100): 4.3 M minor page faults and 9.4 s of system time of 34 CPU s
    -> 0.18 M and 1.1 s, peak memory +20 MB (docs/rl.md "Speed"). Changes no number; a no-op
    (False) where the C library has no ``mallopt``."""
    try:
        mallopt = ctypes.CDLL(ctypes.util.find_library("c") or None).mallopt
    except (OSError, AttributeError):
        return False
    # M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD (glibc's malloc.h); each is set even
    # when an earlier one is refused (a list, not all()'s short-circuiting generator)
    results = [mallopt(option, value) == 1 for option, value in
               ((-1, 1 << 30), (-2, 64 << 20), (-3, 64 << 20))]
    return all(results)


def warn_if_it_never_learns(run: LearnerRun) -> None:
    """Say, before training, when a replay learner (MADQN) will store fewer slots than it
    waits for before its first gradient step: it would end as its untrained network."""
    starts = getattr(run.cfg, "learning_starts", None)
    if starts is None:
        return
    need, stored = max(starts, run.cfg.batch_size), run.episodes * run.scenario.episode_slots
    if stored < need:
        print(f"{run.prog}: warning: {run.algo} stores {stored} slots in {run.episodes}"
              f" episodes, fewer than the {need} it waits for before learning"
              f" ({run.method.section}.learning_starts, {run.method.section}.batch_size): it will"
              " take no gradient step; raise --train-episodes or lower learning_starts",
              file=sys.stderr)


def run_training(run: LearnerRun, checkpoint_every: int, progress: bool
                 ) -> tuple[Trainer, list[dict[str, Any]], float]:
    """Train (from the checkpoint when resuming); returns the trainer, every metrics row and
    this session's wall time. Interrupted, it says where the checkpoint is and re-raises."""
    torch.set_num_threads(1)  # measured faster for these small networks; and deterministic
    keep_freed_memory()
    start = time.perf_counter()
    run = settle_teacher(run)  # experiment cells arrive with 'auto' (train-rl settled it)
    warn_if_it_never_learns(run)
    trainer = make_trainer(run.method, run.scenario, run.cfg, run.episodes, run.discrete,
                           run.matching_weight)
    try:
        rows = train(trainer, run.episodes, run.work, checkpoint_every=checkpoint_every,
                     resume=run.resume, progress=progress, record=run_record(
                         run.record_name, run.settings))
    except KeyboardInterrupt:
        print(f"{run.prog}: checkpoint at episode {trainer.episodes_done} in"
              f" {str(run.work)!r}; {run.resume_hint}", file=sys.stderr)
        raise
    return trainer, rows, time.perf_counter() - start
