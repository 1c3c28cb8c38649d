"""The sweep folder: where cells are staged, installed and their failures recorded, and the
check that a folder holds this experiment's sweep before anything is written into it."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from compare.engine.hashing import grid_sha256
from compare.engine.lock import LOCK
from compare.engine.planning import Job
from compare.engine.steps import utc_now
from compare.engine.supervise import Outcome
from compare.experiments import Experiment
from compare.spec import load_spec
from mfg.runs.config import UserInputError
from mfg.runs.results import make_temp_dir, signals_held, write_json


@dataclass(frozen=True)
class SweepDir:
    root: Path

    @property
    def cells(self) -> Path:
        """``DIR/cells/``: one folder per finished cell."""
        return self.root / "cells"

    @property
    def failed(self) -> Path:
        """``DIR/failed/``: why each failed cell's latest attempt failed."""
        return self.root / "failed"

    def cell(self, key: str) -> Path:
        """The folder of the cell ``key``."""
        return self.cells / key

    def failure(self, key: str) -> Path:
        """The failure record of the cell ``key``."""
        return self.failed / f"{key}.json"

    def new_stage(self, key: str) -> Path:
        """A fresh staging folder for the cell ``key`` (``.KEY.partial-XXXX`` under ``cells/``)."""
        return make_temp_dir(self.cells, f".{key}.partial-")  # the umask's mode, as the cell

    def remove_stale_stages(self) -> list[Path]:
        """Staging folders left by a sweep that was killed (we hold the lock: none is live)."""
        stale = [p for p in self.cells.glob(".*.partial-*") if p.is_dir()]
        for p in stale:
            shutil.rmtree(p, ignore_errors=True)
        return stale

    def install(self, stage: Path, key: str) -> None:
        """Rename a complete staging folder into place (a broken old folder is moved aside
        first: a folder cannot be renamed onto a non-empty one)."""
        final = self.cell(key)
        if not final.exists():
            os.replace(stage, final)
            return
        with signals_held():  # an interruption between the two renames would leave no cell
            aside = Path(tempfile.mkdtemp(dir=self.cells, prefix=f".{key}.partial-old-"))
            os.replace(final, aside / "old")
            os.replace(stage, final)
            shutil.rmtree(aside, ignore_errors=True)

    def record(self, job: Job, outcome: Outcome) -> None:
        """Keep why the latest attempt failed; a success clears it."""
        if outcome.status == "done":
            with contextlib.suppress(FileNotFoundError):
                self.failure(job.key).unlink()
        elif outcome.status == "failed":
            write_json(self.failure(job.key), {
                "cell": job.spec(), "commands": [list(c) for c in job.commands],
                "returncodes": list(outcome.returncodes), "error": outcome.error,
                "stderr_tail": outcome.stderr_tail, "wall_time_s": outcome.wall_time_s,
                "finished": utc_now()})

    def failure_error(self, key: str) -> str | None:
        """The recorded error of the cell's latest failed attempt, or None when it has none."""
        try:
            data = json.loads(self.failure(key).read_text(encoding="utf-8"))
            return str(data.get("error", "failed"))
        except FileNotFoundError:
            return None
        except (OSError, ValueError, AttributeError):
            return "failed (unreadable failure record)"


def check_sweep_folder(out: Path, experiment: Experiment) -> None:
    """Resume only a sweep folder of the same experiment; never write into another kind of
    folder, nor into another experiment's sweep (its ``results.csv`` would be replaced).

    *The same experiment* is the one ``sweep.json`` records: the same name (the file's ``name``
    or stem; the file may have been edited: new grid values and seeds add cells), or the same
    methods, settings and grid (:func:`grid_sha256`: the same file renamed, e.g. the copy
    ``DIR/NAME.toml``). A ``sweep.json`` from before the hash was recorded is compared with
    the experiment file the folder keeps, ``DIR/NAME.toml``."""
    if not out.is_dir() or all(p.name == LOCK for p in out.iterdir()):
        return  # new, or empty but for the lock of a sweep that began it
    record = out / "sweep.json"
    if not record.is_file():
        raise UserInputError(f"--out {str(out)!r} exists and is not a sweep folder: choose an"
                             " empty or new folder")
    try:
        data = json.loads(record.read_text(encoding="utf-8"))
        name = data["experiment"]
        if not isinstance(name, str):
            raise TypeError(name)
    except (OSError, UnicodeDecodeError, ValueError, TypeError, KeyError):
        raise UserInputError(f"{str(record)!r} is unreadable or names no experiment: --out"
                             f" {str(out)!r} cannot be checked; choose another folder"
                             ) from None
    if name == experiment.name:
        return
    recorded = data.get("grid_sha256")
    if not isinstance(recorded, str):  # written before the hash was recorded
        with contextlib.suppress(UserInputError, OSError, ValueError):
            recorded = grid_sha256(load_spec(out / f"{name}.toml").grid_file("mfaoi-sweep"))
    if recorded == grid_sha256(experiment):
        return
    raise UserInputError(f"--out {str(out)!r} holds the sweep of experiment {name!r}, not"
                         f" {experiment.name!r} (other methods, settings or grid): choose"
                         " another folder; a folder resumes only its own experiment")
