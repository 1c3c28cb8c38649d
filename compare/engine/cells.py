"""A cell's folder and the test of *finished*: its completion marker ``cell.json`` matches the
cell and its commands, every listed file is there with its size, and ``run/summary.json``
holds a finite average AoI (:func:`inspect_cell`). The report reads cells through it too."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from compare.engine.planning import Job
from compare.evaluation.page_records import PROG as RECORD_MODULE

MARKER = "cell.json"
SUMMARY = "run/summary.json"


@dataclass(frozen=True)
class CellState:
    """What is on disk for a cell: ``valid`` with its summary and marker, or why not."""

    valid: bool
    reason: str = ""
    summary: dict[str, Any] | None = None
    marker: dict[str, Any] | None = None


def inspect_cell(folder: Path, job: Job) -> CellState:
    """A folder counts only if its marker parses, matches this cell and these commands, every
    listed file is there with its size, and ``run/summary.json`` holds a finite average AoI."""
    if not folder.is_dir():
        return CellState(False, "no folder")
    try:
        marker = json.loads((folder / MARKER).read_text(encoding="utf-8"))
    except FileNotFoundError:
        return CellState(False, f"no {MARKER}")
    except (OSError, ValueError):
        return CellState(False, f"{MARKER} is not valid JSON")
    if not isinstance(marker, dict):
        return CellState(False, f"{MARKER} is not a JSON object")
    # The experiment's name is left out: the same cell from a renamed file is the same cell.
    cell = marker.get("cell")
    if not isinstance(cell, dict) or {**cell, "experiment": None} != {**job.spec(),
                                                                        "experiment": None}:
        return CellState(False, "made for another cell")
    # The commands carry the budget a method uses: a new --eval-episodes redoes every cell, a
    # new --train-episodes only the learners.
    if not same_commands(marker.get("commands"), job.commands):
        return CellState(False, "made by other commands (another budget?)")
    problem = _files_problem(folder, marker.get("files")) or summary_problem(folder)
    if problem:
        return CellState(False, problem)
    summary = json.loads((folder / SUMMARY).read_text(encoding="utf-8"))
    return CellState(True, summary=summary, marker=marker)


def same_commands(marked: Any, commands) -> bool:
    """Whether a marker's commands are these. Two older forms of the same cell are kept, not
    redone (training included): one finished before train-rl's --episodes became
    --train-episodes ran the same command under the old name; one finished before the pages'
    simulations became cell commands lacks only the last, record-writing command
    (:mod:`compare.simulations`), so it counts as finished without its record, which the pages
    list as such (:func:`compare.evaluation.page_records.read_record` gives None)."""
    new = [list(c) for c in commands]
    forms = [new, [_old_train_flag(c) for c in new]]
    if len(new) > 1 and _writes_record(new[-1]):
        forms += [form[:-1] for form in forms]
    return marked in forms


def _old_train_flag(command: list[str]) -> list[str]:
    return ["--episodes" if a == "--train-episodes" else a for a in command]


def _writes_record(command: list[str]) -> bool:
    """Whether a command is ``PYTHON -m compare.simulations ...``."""
    return command[1:3] == ["-m", RECORD_MODULE]


def _files_problem(folder: Path, files: Any) -> str:
    if not isinstance(files, list) or not files:
        return f"{MARKER} lists no files"
    for entry in files:
        try:
            path, size = folder / entry["path"], entry["size"]
        except (TypeError, KeyError):
            return f"{MARKER} has a malformed file entry"
        if not (path.exists() or path.is_symlink()):
            return f"{entry['path']} is missing"
        if not path.is_file():  # a FIFO would block a read, a link to /dev/zero never end
            return f"{entry['path']} is not a regular file (a FIFO, device or folder)"
        if path.stat().st_size != size:
            return f"{entry['path']} changed size"
    return ""


def summary_problem(folder: Path) -> str:
    """Why ``run/summary.json`` of a cell folder does not count (missing, unreadable, no finite
    average AoI), or ``""``."""
    path = folder / SUMMARY
    if path.exists() and not path.is_file():  # a FIFO would block the read below
        return f"{SUMMARY} is not a regular file (a FIFO, device or folder)"
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return f"no {SUMMARY}"
    except (OSError, ValueError):
        return f"{SUMMARY} is not valid JSON"
    value = summary.get("avg_aoi_mean") if isinstance(summary, dict) else None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return f"{SUMMARY} has no finite avg_aoi_mean"
    return ""
