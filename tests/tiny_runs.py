"""What the command-line tests of issue 23 share: the smallest scenario, a greedy train-rl run
into a folder, the check that a refusal is one line on stderr (no traceback) naming what
it should, a solve-mfg folder copied with some of its arrays replaced, and a train-rl
run's driver that presses Ctrl-C once a given episode is done."""

from __future__ import annotations

import io
import os
import shutil
import signal
from pathlib import Path

import numpy as np

from rl.cli import main as train_main

SMALL = ["--set", "num_uavs=2", "--set", "num_sensors=4", "--set", "episode_slots=4"]


def greedy_run(out: Path, *extra: str) -> int:
    """``train-rl --algo greedy`` on :data:`SMALL` into ``out``; its exit code."""
    return train_main(["--algo", "greedy", *SMALL, "--eval-episodes", "2", "--no-progress",
                       "--out", str(out), *extra])


def one_line_error(capsys, *words: str) -> str:
    """stderr since the last read: exactly one line, no traceback, every one of ``words``."""
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, err
    return err


def solution_copy(solution: Path, tmp_path: Path, **arrays) -> Path:
    """A copy of the solve-mfg folder ``solution`` in ``tmp_path / "copy"``, the given arrays
    of its solution.npz replaced (the others, the config's digest included, kept)."""
    copy = tmp_path / "copy"
    shutil.copytree(solution, copy)
    if arrays:
        with np.load(solution / "solution.npz") as d:
            data = {k: d[k] for k in d.files}
        buf = io.BytesIO()
        np.savez(buf, **{**data, **arrays})
        (copy / "solution.npz").write_bytes(buf.getvalue())
    return copy


def interrupted_at(episode: int):
    """``rl.training.train`` that sends this process SIGINT (Ctrl-C) once the metrics row of
    ``episode`` is in: monkeypatch it over ``rl.train_run.train`` to interrupt a train-rl run
    there (the iteration ends, a checkpoint is written, exit code 130)."""
    from rl import training

    def interrupted_train(*a, **kw):
        def on_row(row):
            if row["episode"] == episode:
                os.kill(os.getpid(), signal.SIGINT)
        return training.train(*a, **kw, on_row=on_row)
    return interrupted_train
