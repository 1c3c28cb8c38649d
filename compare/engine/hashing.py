"""Hashing: the sha256 of a cell's files (listed in its completion marker) and of an
experiment's grid (what makes two experiment files the same sweep)."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Collection
from pathlib import Path
from typing import Any

from compare.experiments import Experiment


def file_list(folder: Path, exclude: Collection[str]) -> list[dict[str, Any]]:
    """Every file under ``folder`` but those of ``exclude`` (relative paths: the marker that
    lists them, the logs still being written): its path, size and sha256."""
    out = []
    for p in sorted(folder.rglob("*")):
        if p.is_file() and p.relative_to(folder).as_posix() not in exclude:
            out.append({"path": p.relative_to(folder).as_posix(), "size": p.stat().st_size,
                        "sha256": file_sha256(p)})
    return out


def file_sha256(path: Path) -> str:
    """The sha256 of a file, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def grid_sha256(experiment: Experiment) -> str:
    """A hash of what the experiment's cells are made of: its methods, common settings and grid
    (keys in any order). Seeds and budget are left out: ``--seeds`` and a new budget resume the
    same experiment (they add or redo cells); the name, title and figure are left out too."""
    spec = {"methods": list(experiment.methods),
            "set": [[k, v] for k, v in experiment.settings],
            "grid": sorted([k, list(v)] for k, v in experiment.grid)}
    text = json.dumps(spec, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()
