"""The content check after every checkpoint load on ``--resume`` (``train-rl`` and the seeds
runs): a checkpoint is trusted only when it records the run it belongs to (the algorithm and
the resolved scenario and learner settings) and those equal the run resuming it, and when its
trainer state has the structure (keys, tensor shapes and dtypes) of this run's trainer. A
checkpoint of another scenario or algorithm, an edited ``config.toml``, a foreign or damaged
file is then one line naming the path and what differs, exit 2, instead of a silent resume
under the wrong labels or a traceback."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mfg.runs.config import UserInputError, flatten
from rl.checkpoint import load_checkpoint
from rl.policy import Trainer

RUN_KEY = "run"  # in checkpoint.pt: {"algo": ..., "config": {...}} of the run that wrote it


def run_record(algo: str, config: Mapping[str, Any]) -> dict[str, Any]:
    """What a checkpoint records of its run, as plain JSON data (so that it compares equal
    after the round trip through the file)."""
    return json.loads(json.dumps({"algo": algo, "config": config}, default=str))


def load_resume_state(path: Path, trainer: Trainer, record: Mapping[str, Any]) -> dict[str, Any]:
    """The checkpoint at ``path`` loaded into ``trainer``, after checking that it belongs to the
    run ``record`` describes and fits the trainer; returns the checkpoint (its metrics rows)."""
    state = load_checkpoint(path, ("trainer", "rows", RUN_KEY))
    _check_record(path, state[RUN_KEY], record)
    problem = _structure_problem(state["trainer"], trainer.state_dict(), "trainer")
    if problem is None and not isinstance(state["rows"], list):
        problem = "its metrics rows are not a list"
    if problem is None:
        try:
            trainer.load_state_dict(state["trainer"])
        except (KeyError, TypeError, ValueError, RuntimeError, IndexError) as exc:
            problem = " ".join(str(exc).split())[:200] or type(exc).__name__
    if problem is not None:
        raise UserInputError(f"checkpoint {str(path)!r} does not fit this run ({problem}):"
                             " start again with --overwrite")
    return state


def checkpoint_episodes(path: Path, record: Mapping[str, Any]) -> int:
    """The training episodes the checkpoint at ``path`` holds (its last metrics row's
    ``episode``), after checking that it belongs to the run ``record`` describes (another
    run's checkpoint is refused first, as :func:`load_resume_state` refuses it)."""
    state = load_checkpoint(path, ("rows", RUN_KEY))
    _check_record(path, state[RUN_KEY], record)
    rows = state["rows"]
    return int(rows[-1]["episode"]) if isinstance(rows, list) and rows else 0


def _check_record(path: Path, found: Any, want: Mapping[str, Any]) -> None:
    if not isinstance(found, dict) or not isinstance(found.get("config"), dict):
        raise UserInputError(f"checkpoint {str(path)!r} does not say which run wrote it:"
                             " start again with --overwrite")
    if found.get("algo") != want["algo"]:
        raise UserInputError(f"checkpoint {str(path)!r} was written by {found.get('algo')!r},"
                             f" not {want['algo']!r}: start again with --overwrite")
    have, need = flatten(found["config"]), flatten(want["config"])
    for key in sorted(set(have) | set(need)):
        if have.get(key) != need.get(key):
            raise UserInputError(
                f"checkpoint {str(path)!r} was trained with {key} = {have.get(key)!r}, but the"
                f" run's config.toml says {need.get(key)!r}: resume it with the settings it was"
                " trained with, or start again with --overwrite")


def _structure_problem(found: Any, want: Any, where: str) -> str | None:
    """Why ``found`` (a loaded state) cannot stand for ``want`` (this trainer's own fresh
    state), or None: the same keys and tensor shapes and dtypes throughout. What a fresh
    trainer has not filled yet (an optimiser's empty per-parameter state, a replay buffer's
    arrays) is left to the trainer's own load."""
    if isinstance(want, Mapping):
        if not isinstance(found, Mapping):
            return f"{where} is not a table"
        if not want:  # e.g. a fresh optimiser's state: filled by training
            return None
        if set(found) != set(want):
            odd = sorted(map(str, set(found) ^ set(want)))[:3]
            return f"{where} has other keys ({', '.join(odd)})"
        for k in want:
            problem = _structure_problem(found[k], want[k], f"{where}.{k}")
            if problem is not None:
                return problem
        return None
    if isinstance(want, torch.Tensor):
        if not isinstance(found, torch.Tensor):
            return f"{where} is not a tensor"
        if tuple(found.shape) != tuple(want.shape) or found.dtype != want.dtype:
            return (f"{where} has shape {tuple(found.shape)} {found.dtype}, this run's"
                    f" {tuple(want.shape)} {want.dtype}")
        return None
    if isinstance(want, np.ndarray):
        return None if isinstance(found, np.ndarray) else f"{where} is not an array"
    if isinstance(want, (list, tuple)):
        if not isinstance(found, (list, tuple)) or len(found) != len(want):
            return f"{where} is not a list of {len(want)} entries"
        for i, (f, w) in enumerate(zip(found, want, strict=True)):
            problem = _structure_problem(f, w, f"{where}[{i}]")
            if problem is not None:
                return problem
        return None
    if isinstance(want, (int, float)) and not isinstance(want, bool):
        ok = isinstance(found, (int, float, np.generic)) and not isinstance(found, bool)
        return None if ok else f"{where} is not a number"
    return None
