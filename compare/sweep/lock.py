"""Locking: one sweep per folder at a time (an advisory ``flock`` on ``DIR/.sweep.lock``)."""

from __future__ import annotations

import contextlib
import fcntl
from collections.abc import Iterator
from pathlib import Path

from mfg.runs.config import UserInputError

LOCK = ".sweep.lock"


@contextlib.contextmanager
def locked(root: Path) -> Iterator[None]:
    """One sweep per folder: a second one would take the first one's staging folders for
    stale ones and delete them."""
    root.mkdir(parents=True, exist_ok=True)
    with open(root / LOCK, "w") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise UserInputError(f"another sweep is running in {str(root)!r}") from None
        yield
