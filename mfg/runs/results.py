"""Results folders: every run writes its resolved config, seed, package versions and metrics,
and a folder appears only when the run finished (written beside it, then renamed into place),
so a failed or interrupted run leaves nothing half-written.

Every folder written here carries a marker file (:data:`MARKER`) naming the command that wrote
it; ``--overwrite`` replaces only a folder that carries it and that the same command wrote, and
never the file-system root, the home folder or a parent of it, the working folder or one of its
parents, a git checkout, or the run's own input. While a run works on ``--out`` it holds an
exclusive lock (``.NAME.lock`` beside it), so a second run on the same ``--out`` is refused."""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import sys
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from mfg.runs.config import UserInputError, dumps_toml
from mfg.runs.files import (
    file_mode,
    make_temp_dir,
    package_versions,
    read_json,
    write_json,
    write_text,
)
from mfg.runs.locks import SignalsHeld, out_lock, signals_held
from mfg.runs.startup import mark_finished

# the files and locks of a results folder are imported from here by every command
__all__ = ["MARKER", "NAME_MAX", "check_name", "check_not_input", "check_out_dir",
           "check_out_path", "current_command", "file_mode", "install_folder", "is_ours",
           "make_temp_dir", "out_lock", "package_versions", "read_json",
           "remove_results_folder", "results_dir", "set_command", "signals_held",
           "staged_folder", "write_json", "write_marker", "write_provenance", "write_text",
           "writer_of"]

MARKER = ".mfaoi-results"  # in every folder this tool writes; --overwrite deletes only those

NAME_MAX = 100  # characters of a name a file supplies: it becomes part of file and folder names
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.=+-]*")


def check_name(name: object, where: str) -> str:
    """The one check for every name that a file's content supplies and that becomes a file or
    folder name (an experiment's or a plan's ``name``): one path component of safe characters,
    so that no ``/``, ``..``, absolute path or hidden name can place a file outside ``--out``."""
    if not isinstance(name, str) or len(name) > NAME_MAX or not _NAME.fullmatch(name):
        raise UserInputError(
            f"{where}: name = {name!r} is not allowed: it names files and folders, so it must"
            f" be 1 to {NAME_MAX} letters, digits, '_', '-', '.', '=' or '+', starting with a"
            " letter or digit (no '/', no '..')")
    return name


_COMMAND: list[str] = []  # the command this process runs, e.g. "solve-mfg" (set_command)


def set_command(name: str | None) -> None:
    """Say which command this process runs (``run_command`` does, and ``mfaoi-compare`` names
    its subcommand): it is recorded in the marker of every folder written, and ``--overwrite``
    replaces only a folder the same command wrote. None: no command (library use)."""
    _COMMAND[:] = [] if name is None else [name]


def current_command() -> str | None:
    """The command set by :func:`set_command`, or None."""
    return _COMMAND[0] if _COMMAND else None


def writer_of(folder: Path) -> str | None:
    """The command recorded in ``folder``'s marker, or None (written before commands were
    recorded, or by a library call): such a folder any of our commands may replace."""
    try:
        data = json.loads((folder / MARKER).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    command = data.get("command") if isinstance(data, dict) else None
    return command if isinstance(command, str) else None


def is_ours(folder: Path) -> bool:
    """Whether ``folder`` is a results folder this tool wrote (it carries :data:`MARKER`)."""
    return folder.is_dir() and not folder.is_symlink() and (folder / MARKER).is_file()


def _protected(p: Path) -> str | None:
    """Why ``p`` must never be replaced or deleted, or None."""
    r = p.resolve()
    if r == Path(r.anchor):
        return "the file-system root"
    if r == Path.home().resolve():
        return "the home folder"
    if Path.home().resolve().is_relative_to(r):  # deleting it deletes the home folder too
        return "a parent of the home folder"
    cwd = Path.cwd().resolve()
    if cwd == r:
        return "the working folder"
    if cwd.is_relative_to(r):
        return "a parent of the working folder"
    if (r / ".git").exists():
        return "a git checkout"
    return None


def check_out_path(out: str | Path) -> Path:
    """Refuse an empty ``--out`` and one that must never be replaced (root, home, the working
    folder or a parent of it, a git checkout), whether or not it exists."""
    text = str(out)
    if not text.strip():
        raise UserInputError("--out is empty: name a new folder for the results")
    p = Path(out)
    why = _protected(p)
    if why is not None:
        raise UserInputError(f"--out {text!r} is {why}: name a new folder for the results")
    _check_not_derived(p, text)
    _check_out_route(p, text)
    _check_out_length(p, text)
    return p


# The names a run makes beside its --out NAME, which only that run may touch: its lock, its
# learner's training folder, its staging folder and the folders it moves aside to delete.
_DERIVED = re.compile(r"\.(?P<run>.+?)\.(lock|training|training\.old-.+|partial-.+|old-.+)")


def _check_not_derived(p: Path, text: str) -> None:
    """Refuse an ``--out`` that is a folder or file another run makes beside its own --out
    (``.NAME.training``, ``.NAME.partial-*``, ...): replacing it would pull the working files
    from under that run while it holds its lock, and leave nothing to resume."""
    match = _DERIVED.fullmatch(p.name)
    if match:
        raise UserInputError(f"--out {text!r} is a working name of the run on"
                             f" {str(p.parent / match['run'])!r} (.NAME.lock, .NAME.training,"
                             " .NAME.partial-*, .NAME.old-* are its own): name a new folder")


# The longest name made beside --out: ".NAME.training.old-XXXXXXXX" with its leading dot, when
# --overwrite moves a learner's training folder aside (".NAME.partial-XXXXXXXX" is 18).
DERIVED_NAME_CHARS = 24


def _check_out_route(p: Path, text: str) -> None:
    """Refuse, before anything is made, an ``--out`` whose parents cannot hold it: one that
    lies under a file, or goes through ``..`` after a folder that does not exist (``newdir/..
    /newdir``: making the parents would make ``newdir``, and then refuse it as existing)."""
    for i, part in enumerate(p.parts):
        if part == ".." and i > 0 and not Path(*p.parts[:i]).is_dir():
            raise UserInputError(f"--out {text!r} goes through {str(Path(*p.parts[:i]))!r},"
                                 " which does not exist, and then '..': name the folder"
                                 " without '..'")
    for parent in p.parents:
        if parent.is_dir():
            return
        if parent.exists() or parent.is_symlink():
            raise UserInputError(f"--out {text!r} lies under {str(parent)!r}, which is a file,"
                                 " not a folder: choose another place")


def _check_out_length(p: Path, text: str) -> None:
    """Refuse a final name that the run could not make at its end (the names beside it are
    longer than --out's own): ENAMETOOLONG after the training, with nothing to resume."""
    existing = next((a for a in p.parents if a.is_dir()), Path("."))
    try:
        limit = os.pathconf(existing, "PC_NAME_MAX")
    except (OSError, ValueError):
        limit = 255
    size = len(os.fsencode(p.name))
    if size + DERIVED_NAME_CHARS > limit:
        raise UserInputError(f"--out {text!r}: its last name is {size} bytes long, too long:"
                             f" at most {limit - DERIVED_NAME_CHARS} (the file system's"
                             f" {limit} less the {DERIVED_NAME_CHARS} of the names made"
                             " beside it)")


def check_not_input(out: Path, inputs: Mapping[str, str | Path]) -> None:
    """Refuse an ``--out`` that is an input of the run (``{"--solution": path}``), holds one or
    lies inside one: replacing it would delete what the run reads, writing into it would
    change that input (exit 2, nothing touched)."""
    r = out.resolve()
    for option, path in inputs.items():
        i = Path(path).resolve()
        if r == i or i.is_relative_to(r) or r.is_relative_to(i):
            raise UserInputError(f"--out {str(out)!r} is or holds or lies inside {option}"
                                 f" {str(path)!r}, which this run reads: choose another folder")


def check_out_dir(out: str | Path, overwrite: bool,
                  inputs: Mapping[str, str | Path] | None = None) -> Path:
    """Refuse an ``--out`` that exists unless ``overwrite`` is asked for and the folder is one
    this command wrote; refuse the root, home, its parents, the working folder, its parents,
    git checkouts and the run's ``inputs`` always (exit 2, nothing touched)."""
    p = check_out_path(out)
    check_not_input(p, inputs or {})
    if p.exists() or p.is_symlink():
        why = not_replaceable(p)  # said first: --overwrite is advised only where it works
        if why is not None:
            raise UserInputError(f"--out {str(out)!r} already exists and {why}")
        if not overwrite:
            raise UserInputError(f"--out {str(out)!r} already exists (a results folder of"
                                 f" {writer_of(p) or 'this tool'}): choose another folder or"
                                 " pass --overwrite")
    return p


def not_replaceable(p: Path) -> str | None:
    """Why ``--overwrite`` would not replace the existing ``p`` (a clause), or None: it
    replaces only a results folder this command wrote."""
    if p.is_symlink():
        return (f"is a symbolic link (to {os.readlink(p)!r}): --overwrite never follows or"
                " replaces a link; choose the folder itself or another one")
    if not p.is_dir():
        return "is a file, not a folder: choose another folder"
    if not is_ours(p):
        return (f"was not written by this tool (it has no {MARKER}): --overwrite replaces"
                " only results folders; choose another folder")
    writer = writer_of(p)
    if writer is not None and writer != current_command():
        return (f"was written by {writer}, not by {current_command() or 'this call'}:"
                " --overwrite replaces only a folder of the same command; choose another"
                " folder")
    return None


def remove_results_folder(folder: Path) -> None:
    """Delete a folder this tool wrote (moved aside first, then removed); a folder without the
    marker, or a protected one, is refused and left as it is."""
    if not (folder.exists() or folder.is_symlink()):
        return
    why = _protected(folder)
    if why is not None or not is_ours(folder):
        reason = why or f"not written by this tool (no {MARKER})"
        raise UserInputError(f"refusing to delete {str(folder)!r}: it is {reason}")
    with signals_held():  # no empty aside folder, no half-moved or half-deleted folder
        shutil.rmtree(_move_aside(folder), ignore_errors=True)


def _move_aside(folder: Path) -> Path:
    """Move ``folder`` into a fresh hidden folder beside it (one rename, so its name is free at
    once) and return that folder, for the caller to delete."""
    aside = make_temp_dir(folder.parent, f".{folder.name}.old-")
    os.replace(folder, aside / folder.name)
    return aside


def install_folder(stage: Path, final: Path, overwrite: bool, finishes: bool = False) -> None:
    """Put the finished ``stage`` folder in place of ``final``. An existing ``final`` is
    replaced only with ``overwrite`` and only if this tool wrote it; otherwise (another run
    wrote it meanwhile) this is refused and ``stage`` is kept for the caller to remove.
    ``finishes``: ``final`` is the command's own results folder, so a signal seen once it is
    in place leaves the exit code 0 (:func:`mfg.runs.startup.mark_finished`)."""
    if final.exists() or final.is_symlink():
        if not overwrite:
            raise UserInputError(f"--out {str(final)!r} was written by another run while this"
                                 " one worked: choose another folder or pass --overwrite")
        check_out_dir(final, overwrite=True)  # still ours, still not a protected folder
        with signals_held():  # an interruption between the two renames would lose both
            aside = _move_aside(final)
            os.rename(stage, final)
            if finishes:
                mark_finished(final)
            shutil.rmtree(aside, ignore_errors=True)  # no half-deleted hidden folder either
    else:
        with signals_held():  # a signal seen after the rename finds the run finished
            os.rename(stage, final)
            if finishes:
                mark_finished(final)


def write_marker(folder: Path, **about: Any) -> None:
    """Write the marker that says this tool wrote ``folder`` (with ``about``, e.g. its argv),
    naming the command that may replace it with ``--overwrite``."""
    marker: dict[str, Any] = {"written_by": "mfaoi", **about}
    if current_command() is not None:
        marker["command"] = current_command()
    write_json(folder / MARKER, marker)


@contextlib.contextmanager
def staged_folder(final: Path, overwrite: bool, finishes: bool = False) -> Iterator[Path]:
    """Yield a fresh hidden folder beside ``final`` to fill; on success it is put in place of
    ``final`` (:func:`install_folder`), on any exception (Ctrl-C and SIGTERM included) it is
    removed and ``final`` is untouched. No signal falls between creating it and the ``try``."""
    held = SignalsHeld()
    stage: Path | None = None
    try:
        held.hold()
        stage = make_temp_dir(final.parent, f".{final.name}.partial-")
        held.release()  # a signal that came meanwhile is raised here, inside the try
        yield stage
        install_folder(stage, final, overwrite, finishes)  # holds signals for the swap
    except BaseException as exc:
        if stage is not None:
            shutil.rmtree(stage, ignore_errors=True)  # nothing left once it is installed
        if isinstance(exc, OSError) and not exc.filename:  # a file-size limit, a full disk:
            exc.filename = str(final)  # the error names no file, so name the folder
        raise
    finally:
        held.release()


def write_provenance(folder: Path, config: Mapping[str, Any], seed: int,
                     command: list[str] | None = None) -> None:
    """What made a run: ``config.toml`` (resolved), ``seed.txt``, ``versions.json`` and
    ``command.json``, written into ``folder``, and the marker that says this tool wrote it."""
    argv = command if command is not None else sys.argv
    write_marker(folder, argv=argv)
    write_text(folder / "config.toml", dumps_toml(config))
    write_text(folder / "seed.txt", f"{seed}\n")
    write_json(folder / "versions.json", package_versions())
    write_json(folder / "command.json", {"argv": argv})


@contextlib.contextmanager
def results_dir(out: str | Path, *, overwrite: bool = False, config: Mapping[str, Any],
                seed: int, command: list[str] | None = None,
                inputs: Mapping[str, str | Path] | None = None) -> Iterator[Path]:
    """Yield a staging folder to fill; on success it replaces ``out`` atomically.

    The staging folder already holds ``config.toml`` (the resolved config), ``seed.txt``,
    ``versions.json`` and the marker. On any exception (Ctrl-C and SIGTERM included) it is
    removed and ``out`` is untouched. A second run on the same ``out`` is refused while this
    one holds it, and ``out`` appearing meanwhile is never replaced without ``overwrite``.
    """
    final = check_out_dir(out, overwrite, inputs)
    with out_lock(final):
        check_out_dir(final, overwrite, inputs)  # a run holding the lock before may have written it
        with staged_folder(final, overwrite, finishes=True) as stage:
            write_provenance(stage, config, seed, command)
            yield stage
