"""What the command-line tests of issue 23 share: the smallest scenario, a greedy train-rl run
into a folder, and the check that a refusal is one line on stderr (no traceback) naming what
it should."""

from __future__ import annotations

from pathlib import Path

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
