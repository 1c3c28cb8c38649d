"""The files of a results folder, written atomically (a reader sees the old file or the new
one, never half) with the umask's modes, and read back with one-line errors; the package
versions every run records."""

from __future__ import annotations

import contextlib
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
from functools import cache
from importlib import metadata
from pathlib import Path
from typing import Any

from mfg.runs.config import UserInputError, check_regular_file

_PACKAGES = ("mfaoi", "numpy", "scipy", "casadi", "torch", "matplotlib", "numba", "pettingzoo",
             "gymnasium")


def package_versions() -> dict[str, str]:
    """Versions of Python, the platform and every package a result depends on, and the commit
    of this package's code (:func:`source_revision`): the version number alone does not change
    between commits, so a record made by other code than today's is visible as such."""
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    out["mfaoi_commit"] = source_revision()
    return out


def _git(folder: Path, *args: str) -> str | None:
    """A git command's output in ``folder``; None where git or a checkout is not."""
    try:
        done = subprocess.run(["git", *args], capture_output=True, text=True, timeout=10,
                              cwd=folder)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


# What a run's numbers cannot depend on: the pages and notes. A seeds run writing its page into
# the checkout it runs from (``--docs docs/reports``) leaves the code as committed.
NOT_CODE = (":(exclude)docs", ":(exclude,glob)**/*.md")


def revision_of(folder: Path) -> str:
    """The git commit of the checkout of this project that holds ``folder`` (short hash,
    ``+dirty`` when a tracked file other than the docs differs from it); ``unknown`` where
    ``folder`` is in no checkout of this project (an installed wheel, no git)."""
    top = _git(folder, "rev-parse", "--show-toplevel")
    if top is None or not (Path(top) / "mfg" / "runs" / "files.py").is_file():
        return "unknown"  # not our checkout (e.g. site-packages inside someone's repository)
    commit = _git(folder, "rev-parse", "--short", "HEAD")
    if commit is None:
        return "unknown"
    dirty = _git(Path(top), "status", "--porcelain", "--untracked-files=no", "--", ".",
                 *NOT_CODE)
    return commit + ("+dirty" if dirty else "")


@cache  # one process runs one version of the code
def source_revision() -> str:
    """:func:`revision_of` the running code's own folder."""
    return revision_of(Path(__file__).resolve().parent)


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


def umask() -> int:
    """This process's umask (read without changing it where Linux shows it)."""
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    mask = os.umask(0o022)  # elsewhere: set and put back at once
    os.umask(mask)
    return mask


def file_mode() -> int:
    """The mode a new results file gets: 0666 less the umask, as ``open`` would give it
    (``mkstemp`` alone makes every file 0600, so a colleague in the group could not read it)."""
    return 0o666 & ~umask()


def make_temp_dir(parent: Path, prefix: str) -> Path:
    """A fresh hidden folder in ``parent`` with the umask's mode (``mkdtemp`` makes it 0700,
    and a staging folder becomes the results folder as it is)."""
    folder = Path(tempfile.mkdtemp(dir=parent, prefix=prefix))
    os.chmod(folder, 0o777 & ~umask())
    return folder


def write_text(path: Path, text: str) -> None:
    """Write a text file atomically: a reader sees the old file or the new one, never half.
    A failed write names the file (``EFBIG``, ``ENOSPC`` come without a name)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, file_mode())
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if exc.filename is None:
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
        raise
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


def read_json(path: Path, what: str = "file", keys: tuple[str, ...] = ()) -> Any:
    """Read a JSON file we wrote; a missing, corrupt or incomplete one is one line, exit 2."""
    check_regular_file(path, what)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise UserInputError(f"{what} {str(path)!r} is not valid JSON: {exc}") from None
    missing = [k for k in keys if not isinstance(data, dict) or k not in data]
    if missing:
        raise UserInputError(f"{what} {str(path)!r} lacks {', '.join(missing)}")
    return data
