"""``train-rl`` for a learner: resolve the run (:mod:`rl.train_run`), train and evaluate it
through the one run API (:func:`rl.run_api.run`), then write its results folder (the learning
curve, ``policy.pt``, the summary) and rename the training folder to ``--out`` in one step.

Apart from :mod:`rl.train_run` because the run API trains a learner through that module's
:func:`rl.train_run.run_training`: the command sits above both."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

from mfg.runs.config import UserInputError, dumps_toml
from mfg.runs.files import write_text
from mfg.runs.locks import signals_held
from mfg.runs.results import (
    check_out_path,
    install_folder,
    out_lock,
    read_json,
    remove_results_folder,
)
from rl import run_api
from rl.auto_guide import TEACHER_SEARCH_FILE
from rl.eval_files import print_evaluation, write_evaluation
from rl.final_check import FINAL_CHECK_FILE
from rl.learned import POLICY_FILE
from rl.plots import plot_learning_curve
from rl.run_api import Budget, Evaluation, Inputs, Record
from rl.train_run import (
    LearnerRun,
    TrainOptions,
    check_run_options,
    note_resumed,
    resolve_fresh,
    resolve_resumed,
    save_policy,
    settle_teacher,
    start_work_dir,
    trained_episodes,
    work_dir,
)
from rl.training import CHECKPOINT


def write_results(run: LearnerRun, record: Record, overwrite: bool) -> None:
    """The run's record (its seeded evaluation with common random numbers, the heuristics'
    episodes): the learning curve, ``policy.pt`` and the summary; then the training folder
    becomes ``--out`` in one rename."""
    trainer, rows, res = record.trainer, list(record.rows), record.result
    plot_learning_curve(run.work / "learning_curve.png", rows, run.algo,
                        (f"trained policy, evaluated: {res.mean:.3f} ± {res.ci95:.3f} s"
                         f" ({run.eval_episodes} episodes)", res.mean))
    save_policy(run.work / POLICY_FILE, run.algo, run.scenario, run.cfg, trainer)
    recent = rows[-max(1, len(rows) // 10):]
    search = run.work / TEACHER_SEARCH_FILE
    teacher = {"teacher_search": read_json(search, "teacher search")} if search.is_file() else {}
    check = run.work / FINAL_CHECK_FILE  # the end of a warm-started run (rl/final_check.py)
    if check.is_file():
        teacher["final_check"] = read_json(check, "final check")
    write_evaluation(run.work, res, run.scenario, run.algo, preset=run.preset,
                     training_episodes=trainer.episodes_done,
                     train_avg_aoi_last10pct=sum(r["avg_aoi"] for r in recent) / len(recent),
                     # wall time of this session: set-up, checkpoints and logging included
                     train_seconds_this_session=record.train_seconds,
                     # rollouts and updates only, summed over every session of the run
                     iteration_seconds_total=sum(r["seconds"] for r in rows), **teacher)
    # replaces only a folder we wrote; the config then names the teacher where it will lie
    with signals_held():
        record_teacher_at_out(run)
        install_folder(run.work, run.out, overwrite=overwrite, finishes=True)
    print_evaluation(f"{run.algo} after {trainer.episodes_done} training episodes", res,
                     run.out)


def record_teacher_at_out(run: LearnerRun) -> None:
    """Rewrite the training folder's ``config.toml`` so that a teacher solved inside it
    (``ppo.guide_solution``, e.g. ``.NAME.training/teacher_mfg``) is named where it lies once
    the folder becomes ``--out``: the finished run's config can then be given to
    ``--config`` again."""
    solution = getattr(run.cfg, "guide_solution", "")
    work = run.work.resolve()
    if not solution or not Path(solution).resolve().is_relative_to(work):
        return
    moved = Path(run.out).resolve() / Path(solution).resolve().relative_to(work)
    write_text(run.work / "config.toml",
               dumps_toml(replace(run, cfg=replace(run.cfg, guide_solution=str(moved))).settings))


def say_if_trained(run: LearnerRun) -> None:
    """Where an interrupt came after the training (in the final evaluation), say where its
    checkpoint is and that --resume finishes the run (the training loop says so itself when
    it is interrupted)."""
    try:
        done = trained_episodes(run) if (run.work / CHECKPOINT).is_file() else 0
    except UserInputError:
        return
    if done >= run.episodes:
        print(f"{run.prog}: trained {done} episodes (checkpoint in {str(run.work)!r}); the"
              f" evaluation was interrupted: {run.resume_hint}", file=sys.stderr)


def train_learner(args: TrainOptions) -> int:
    """``train-rl`` for a learner: resolve the run, train and evaluate it through the one run
    API (:func:`rl.run_api.run`), write its results folder; one run at a time on ``--out``
    (and its training folder)."""
    check_run_options(args)
    out = check_out_path(args.out)  # never the working folder, home, ...
    with out_lock(out):
        return _train_learner(args, Path(args.out))


def _train_learner(args: TrainOptions, out: Path) -> int:
    work = work_dir(out)
    if args.resume:
        run = resolve_resumed(args, out, work)
        note_resumed(run)
    else:
        run = resolve_fresh(args, out, work)
        start_work_dir(run)
        try:
            run = settle_teacher(run)
        except UserInputError:  # refused before any training: nothing of the run is left
            remove_results_folder(work)
            raise
    try:
        record = run_api.run(run.algo, run.scenario, Budget(run.episodes, run.eval_episodes),
                             run.scenario.seed, Evaluation(progress=f"evaluate {run.algo}"
                                                           if args.progress else None),
                             Inputs(training=run, checkpoint_every=args.checkpoint_every,
                                    training_progress=args.progress))
    except KeyboardInterrupt:
        say_if_trained(run)
        raise
    write_results(run, record, args.overwrite)
    return 0
