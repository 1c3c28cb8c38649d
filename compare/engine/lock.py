"""Locking: one writer per experiment folder at a time. It is the project's one lock
(:func:`mfg.runs.locks.out_lock`, a ``.NAME.lock`` beside the folder, released when the process
ends however it ends), so a sweep, a seeds run and a results folder's writer exclude each other
the same way."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

from mfg.runs.locks import out_lock

# The lock file inside the folder that sweeps held before they took the project's lock: a folder
# holding nothing else is still an empty one (compare.engine.folder.check_sweep_folder).
LOCK = ".sweep.lock"


@contextlib.contextmanager
def locked(root: Path) -> Iterator[None]:
    """Hold the folder's lock (a second holder is refused, exit 2) and make the folder: a
    second sweep would take the first one's staging folders for stale ones and delete them."""
    with out_lock(root):
        root.mkdir(parents=True, exist_ok=True)
        yield
