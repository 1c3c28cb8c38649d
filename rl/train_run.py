"""``train-rl`` for the learners: resolve the config, train with checkpoints (resumable), then
evaluate the trained policy with common random numbers and write the results folder.

While it trains, the run lives in ``.<out>.training/`` beside ``--out`` (config, seed, versions,
``run.json``, ``metrics.csv``, ``checkpoint.pt``); ``--resume`` continues it from there; when
the evaluation is written the folder is renamed to ``--out`` in one step.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import torch

from mfg.runs.config import (
    UserInputError,
    from_mapping,
    merge,
    parse_overrides,
    read_toml,
    to_mapping,
)
from mfg.runs.results import (
    check_out_dir,
    install_folder,
    read_json,
    remove_results_folder,
    write_json,
    write_provenance,
)
from mfg.system.scenario import Scenario
from rl.checkpoint import save_checkpoint
from rl.eval_files import print_evaluation, write_evaluation
from rl.evaluate import evaluate
from rl.learned import POLICY_FILE
from rl.memory import check_training_memory
from rl.methods import LEARNERS, learner
from rl.plots import plot_learning_curve
from rl.policy import Trainer
from rl.train_config import PAPER_EPISODES, resolve
from rl.training import CHECKPOINT, train


def work_dir(out: Path) -> Path:
    return out.parent / f".{out.name}.training"


def resolve_configs(algo: str, preset: str, data: dict[str, Any]) -> tuple[Scenario, Any]:
    """(scenario, learner config) from the merged file + --set mapping."""
    method = learner(algo)
    data = dict(data)
    for other in {m.section for m in map(learner, LEARNERS)} - {method.section}:
        if other in data:
            raise UserInputError(f"[{other}] settings do not apply to --algo {algo}")
    data.pop("heuristics", None)
    table = data.pop(method.section, {})
    if not isinstance(table, dict):
        raise UserInputError(f"{method.section} must be a table of settings, got {table!r}")
    scenario = from_mapping(Scenario, data)
    if preset != "default" and not method.presets:
        raise UserInputError(f"--preset {preset} applies to the PPO learners only")
    for key, value in method.fixed.items():
        if key in table and str(table[key]).lower() != str(value).lower():
            raise UserInputError(f"{method.section}.{key} = {table[key]!r} contradicts --algo"
                                 f" {algo} (which sets {key} = {str(value).lower()})")
    table = {k: v for k, v in table.items() if k not in method.fixed}
    cfg = resolve(method.config, preset, method.fixed, table, prefix=f"{method.section}.")
    if method.check_scenario is not None:
        method.check_scenario(cfg, scenario)
    return scenario, cfg


def make_trainer(algo: str, scenario: Scenario, cfg: Any, episodes: int) -> Trainer:
    return learner(algo).make_trainer(scenario, cfg, episodes)


def save_policy(path: Path, algo: str, scenario: Scenario, cfg: Any, trainer: Trainer) -> None:
    save_checkpoint(path, {"algo": algo, "scenario": to_mapping(scenario),
                           "config": to_mapping(cfg), "weights": trainer.weights()})


def train_learner(args: argparse.Namespace) -> int:
    torch.set_num_threads(1)  # measured faster for these small networks; and deterministic
    out = Path(args.out)
    work = work_dir(out)
    for name, value, lo in (("--eval-episodes", args.eval_episodes, 2),
                            ("--checkpoint-every", args.checkpoint_every, 1)):
        if value < lo:
            raise UserInputError(f"{name} = {value} is out of range: allowed [{lo}, inf]")
    if args.episodes is not None and args.episodes < 1:
        raise UserInputError(f"--episodes = {args.episodes} is out of range: allowed [1, inf]")
    if args.resume:
        if out.exists():
            raise UserInputError(f"--out {str(out)!r} already holds a finished run: nothing to"
                                 " resume")
        if not (work / CHECKPOINT).is_file():
            raise UserInputError(f"no interrupted run to resume at {str(work)!r}")
        if args.config or args.overrides or args.seed is not None or args.preset != "default":
            raise UserInputError("--resume continues with the run's own config: drop --config,"
                                 " --set, --seed and --preset")
        run = read_json(work / "run.json", "run file", ("algo", "episodes", "eval_episodes"))
        if run["algo"] != args.algo:
            raise UserInputError(f"the run at {str(work)!r} trains {run['algo']}, not"
                                 f" {args.algo}")
        data = read_toml(work / "config.toml")
        scenario, cfg = resolve_configs(args.algo, "default", data)
        check_training_memory(args.algo, scenario, cfg, run["eval_episodes"])
        episodes = args.episodes if args.episodes is not None else run["episodes"]
        eval_episodes = run["eval_episodes"]
    else:
        check_out_dir(out, args.overwrite)
        if work.exists() and not args.overwrite:
            raise UserInputError(f"an interrupted run of --out {str(out)!r} exists: continue it"
                                 " with --resume or start again with --overwrite")
        data = merge(read_toml(args.config) if args.config else {},
                     parse_overrides(args.overrides))
        if args.seed is not None:
            data["seed"] = args.seed
        scenario, cfg = resolve_configs(args.algo, args.preset, data)
        check_training_memory(args.algo, scenario, cfg, args.eval_episodes)  # before any file
        episodes = args.episodes if args.episodes is not None else PAPER_EPISODES
        eval_episodes = args.eval_episodes
        remove_results_folder(work)  # only a folder this tool wrote
        config = {**to_mapping(scenario), learner(args.algo).section: to_mapping(cfg)}
        write_provenance(work, config, scenario.seed)
        write_json(work / "run.json", {"algo": args.algo, "preset": args.preset,
                                       "episodes": episodes, "eval_episodes": eval_episodes})
    start = time.perf_counter()
    trainer = make_trainer(args.algo, scenario, cfg, episodes)
    try:
        rows = train(trainer, episodes, work, checkpoint_every=args.checkpoint_every,
                     resume=args.resume, progress=not args.no_progress)
    except KeyboardInterrupt:
        print(f"train-rl: checkpoint at episode {trainer.episodes_done} in {str(work)!r};"
              " continue with --resume", file=sys.stderr)
        raise
    train_s = time.perf_counter() - start
    # ---- final seeded evaluation with common random numbers (the heuristics' episodes) ----
    policy = trainer.policy(args.algo)
    res = evaluate(policy, scenario, eval_episodes, scenario.seed)
    plot_learning_curve(work / "learning_curve.png", rows, args.algo)
    save_policy(work / POLICY_FILE, args.algo, scenario, cfg, trainer)
    recent = rows[-max(1, len(rows) // 10):]
    write_evaluation(work, res, scenario, args.algo, preset=args.preset,
                     training_episodes=trainer.episodes_done,
                     train_avg_aoi_last10pct=sum(r["avg_aoi"] for r in recent) / len(recent),
                     # wall time of this session: set-up, checkpoints and logging included
                     train_seconds_this_session=train_s,
                     # rollouts and updates only, summed over every session of the run
                     iteration_seconds_total=sum(r["seconds"] for r in rows))
    install_folder(work, out, overwrite=args.overwrite)  # replaces only a folder we wrote
    print_evaluation(f"{args.algo} after {trainer.episodes_done} training episodes", res, out)
    return 0
