"""Results folders: every run writes its resolved config, seed, package versions and metrics,
and a folder appears only when the run finished (written beside it, then renamed into place),
so a failed or interrupted run leaves nothing half-written."""

from __future__ import annotations

import contextlib
import json
import math
import os
import platform
import shutil
import sys
import tempfile
from collections.abc import Iterator, Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

from mfg.config import UserInputError, dumps_toml

_PACKAGES = ("mfaoi", "numpy", "scipy", "casadi", "torch", "matplotlib", "numba", "pettingzoo",
             "gymnasium")


def package_versions() -> dict[str, str]:
    """Versions of Python, the platform and every package a result depends on."""
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def write_json(path: Path, data: Any) -> None:
    """Write strict JSON atomically (temp file in the same folder, then rename); NaN and
    infinities, which JSON cannot hold, are written as null."""
    text = json.dumps(_finite(data), indent=2, default=_json_default, allow_nan=False)
    write_text(path, text + "\n")


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if hasattr(obj, "tolist"):  # numpy arrays and scalars
        return _finite(obj.tolist())
    return obj


def write_text(path: Path, text: str) -> None:
    """Write a text file atomically: a reader sees the old file or the new one, never half."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _json_default(obj: Any) -> Any:
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if hasattr(obj, "item"):
        return obj.item()
    raise TypeError(f"cannot write {type(obj).__name__} as JSON")


def check_out_dir(out: str | Path, overwrite: bool) -> Path:
    """Refuse to overwrite an existing results folder unless asked to (exit 2, nothing lost)."""
    p = Path(out)
    if p.exists() and not overwrite:
        raise UserInputError(f"--out {str(p)!r} already exists: choose another folder or pass"
                             " --overwrite")
    if p.exists() and not p.is_dir():
        raise UserInputError(f"--out {str(p)!r} exists and is not a folder")
    return p


def write_provenance(folder: Path, config: Mapping[str, Any], seed: int,
                     command: list[str] | None = None) -> None:
    """What made a run: ``config.toml`` (resolved), ``seed.txt``, ``versions.json`` and
    ``command.json``, written into ``folder``."""
    write_text(folder / "config.toml", dumps_toml(config))
    write_text(folder / "seed.txt", f"{seed}\n")
    write_json(folder / "versions.json", package_versions())
    write_json(folder / "command.json", {"argv": command if command is not None else sys.argv})


@contextlib.contextmanager
def results_dir(out: str | Path, *, overwrite: bool = False, config: Mapping[str, Any],
                seed: int, command: list[str] | None = None) -> Iterator[Path]:
    """Yield a staging folder to fill; on success it replaces ``out`` atomically.

    The staging folder already holds ``config.toml`` (the resolved config), ``seed.txt`` and
    ``versions.json``. On any exception (Ctrl-C included) it is removed and ``out`` is untouched.
    """
    final = check_out_dir(out, overwrite)
    final.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name}.partial-"))
    try:
        write_provenance(stage, config, seed, command)
        yield stage
        if final.exists():
            shutil.rmtree(final)
        os.replace(stage, final)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
