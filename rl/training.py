"""The training driver shared by every learner: iterations until the episode budget, a
per-iteration metrics CSV, a progress bar with the running average AoI, TensorBoard when it is
installed, atomic checkpoints every K episodes and on Ctrl-C, and resuming from them.

A learner is a :class:`rl.policy.Trainer` (``PPOTrainer``, ``DQNTrainer``): ``iterate() ->
dict`` (one metrics row), ``episodes_done``, ``episodes_per_iteration``, ``state_dict()`` and
``load_state_dict()``.
"""

from __future__ import annotations

import csv
import importlib.util
import io
import math
import signal
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from mfg.runs.files import write_json
from mfg.runs.progress import progress as progress_bar
from mfg.runs.progress import say
from mfg.runs.results import write_text
from rl.checkpoint import save_checkpoint
from rl.final_check import FINAL_CHECK_FILE
from rl.policy import Trainer
from rl.resume import RUN_KEY, load_resume_state

CHECKPOINT = "checkpoint.pt"
METRICS = "metrics.csv"
TIMING_COLUMNS = ("agent_steps_per_s", "seconds")  # differ between otherwise identical runs


def write_metrics(path: Path, rows: list[dict[str, Any]]) -> None:
    """``metrics.csv``: one row per iteration (floats with 9 significant digits); nothing is written
    for no rows."""
    if not rows:
        return
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.9g}" if isinstance(v, float) else v) for k, v in r.items()})
    write_text(path, buf.getvalue())


TENSORBOARD_MISSING = ("train-rl: TensorBoard is not installed, so no tensorboard/ event files"
                       " are written (metrics.csv has every value): pip install tensorboard,"
                       " or install with -e '.[dev]'")


def _tensorboard(folder: Path, announce: bool = True):
    """A TensorBoard writer into ``folder/tensorboard``, or None when the package is missing
    (then one line says so, where the run shows progress: not a silent skip)."""
    if importlib.util.find_spec("tensorboard") is None:
        if announce:
            print(TENSORBOARD_MISSING, file=sys.stderr, flush=True)
        return None
    from torch.utils.tensorboard import SummaryWriter
    return SummaryWriter(str(folder / "tensorboard"))


class _StopFlag:
    """SIGINT handler: the first Ctrl-C asks to stop after the current iteration (then a
    checkpoint is written); a second one interrupts at once."""

    def __init__(self) -> None:
        self.requested = False

    def __call__(self, signum, frame) -> None:  # noqa: ARG002
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True


def finish(trainer: Trainer, folder: Path, progress: bool) -> None:
    """The learner's last step once its budget is trained (``finish()``: PPO's final check
    against its warm start, rl/final_check.py), before the last checkpoint; what it found
    goes to ``final_check.json`` and is said on a run that shows progress."""
    found = trainer.finish()
    if found is None:
        return
    write_json(folder / FINAL_CHECK_FILE, found.as_dict())
    if progress:
        say("train-rl", found.sentence())


def train(trainer: Trainer, episodes: int, folder: Path, *, checkpoint_every: int,
          resume: bool, progress: bool = True,
          on_row: Callable[[dict[str, Any]], None] | None = None,
          record: Mapping[str, Any] | None = None) -> list[dict[str, Any]]:
    """Train until ``episodes`` episodes; returns all metrics rows. Raises KeyboardInterrupt
    after writing a checkpoint when interrupted. ``record`` (:func:`rl.resume.run_record`:
    the algorithm and resolved settings) goes into every checkpoint, and a resumed checkpoint
    must carry the same one (:func:`rl.resume.load_resume_state`)."""
    rows: list[dict[str, Any]] = []
    ckpt = folder / CHECKPOINT
    if resume:
        if record is None:
            raise ValueError("resuming needs the run's record to check the checkpoint against")
        state = load_resume_state(ckpt, trainer, record)
        rows = state["rows"]
        write_metrics(folder / METRICS, rows)  # drop rows written after the checkpoint
    tb = _tensorboard(folder, announce=progress)
    stop = _StopFlag()
    old = signal.signal(signal.SIGINT, stop)
    last_ckpt = trainer.episodes_done

    def checkpoint() -> None:
        state = {"trainer": trainer.state_dict(), "rows": rows}
        if record is not None:  # which run it belongs to: checked when it is resumed
            state[RUN_KEY] = dict(record)
        save_checkpoint(ckpt, state)

    try:
        # a bar on a terminal, plain lines in a log (nohup, batch jobs): never silent
        with progress_bar(episodes, "train", initial=trainer.episodes_done,
                          enabled=progress, prog="train-rl") as bar:
            while trainer.episodes_done < episodes:
                row = trainer.iterate()
                rows.append(row)
                if on_row is not None:
                    on_row(row)
                if tb is not None:
                    for k, v in row.items():
                        if isinstance(v, float) and math.isfinite(v):
                            tb.add_scalar(k, v, row["episode"])
                recent = rows[-20:]
                bar.update(trainer.episodes_per_iteration)
                # the latest update's training episodes, and what the trailing mean is
                bar.set_postfix_str(f"training avg AoI {row['avg_aoi']:.3f} s this update,"
                                    f" {sum(r['avg_aoi'] for r in recent) / len(recent):.3f} s"
                                    f" over the last {len(recent)} updates")
                write_metrics(folder / METRICS, rows)
                if trainer.episodes_done >= episodes:
                    finish(trainer, folder, progress)
                if (trainer.episodes_done - last_ckpt >= checkpoint_every
                        or trainer.episodes_done >= episodes or stop.requested):
                    checkpoint()
                    last_ckpt = trainer.episodes_done
                if stop.requested:
                    raise KeyboardInterrupt
    finally:
        signal.signal(signal.SIGINT, old)
        if tb is not None:
            tb.close()
    return rows
