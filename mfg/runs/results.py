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
import fcntl
import json
import math
import os
import platform
import re
import shutil
import signal
import sys
import tempfile
import threading
from collections.abc import Iterator, Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

from mfg.runs.config import UserInputError, check_regular_file, dumps_toml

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
    _check_out_route(p, text)
    _check_out_length(p, text)
    return p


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
    text = str(out)
    if p.exists() or p.is_symlink():
        if not overwrite:
            raise UserInputError(f"--out {text!r} already exists: choose another folder or pass"
                                 " --overwrite")
        if p.is_symlink():
            raise UserInputError(f"--out {text!r} is a symbolic link (to"
                                 f" {os.readlink(p)!r}): --overwrite never follows or replaces"
                                 " a link; choose the folder itself or another one")
        if not p.is_dir():
            raise UserInputError(f"--out {text!r} exists and is a file, not a folder")
        if not is_ours(p):
            raise UserInputError(f"--out {text!r} was not written by this tool (it has no"
                                 f" {MARKER}): --overwrite replaces only results folders;"
                                 " choose another folder")
        writer = writer_of(p)
        if writer is not None and writer != current_command():
            raise UserInputError(f"--out {text!r} was written by {writer}, not by"
                                 f" {current_command() or 'this call'}: --overwrite replaces"
                                 " only a folder of the same command; choose another folder")
    return p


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


def install_folder(stage: Path, final: Path, overwrite: bool) -> None:
    """Put the finished ``stage`` folder in place of ``final``. An existing ``final`` is
    replaced only with ``overwrite`` and only if this tool wrote it; otherwise (another run
    wrote it meanwhile) this is refused and ``stage`` is kept for the caller to remove."""
    if final.exists() or final.is_symlink():
        if not overwrite:
            raise UserInputError(f"--out {str(final)!r} was written by another run while this"
                                 " one worked: choose another folder or pass --overwrite")
        check_out_dir(final, overwrite=True)  # still ours, still not a protected folder
        with signals_held():  # an interruption between the two renames would lose both
            aside = _move_aside(final)
            os.rename(stage, final)
            shutil.rmtree(aside, ignore_errors=True)  # no half-deleted hidden folder either
    else:
        os.rename(stage, final)


class _SignalsHeld:
    """SIGINT and SIGTERM held back (recorded, not lost) while a file is created and the code
    that removes it is armed, or while one folder is swapped for another: a Ctrl-C or ``kill``
    that lands in between would otherwise leave a lock file or an empty folder behind, or lose
    a replaced folder. :meth:`hold` swaps in handlers that only record a signal; :meth:`release`
    puts the previous handlers back and delivers what arrived meanwhile to them.

    Handlers, not the thread's signal mask: a process with more than one thread (numpy's
    OpenBLAS starts one) takes a ``kill`` on any thread that does not block it, and Python runs
    the handler in the main thread all the same. Outside the main thread (where Python runs no
    handler and cannot set one) it does nothing."""

    _SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self._before: dict[int, Any] | None = None
        self._caught: list[int] = []

    def _record(self, signum: int, frame: Any) -> None:
        self._caught.append(signum)

    def hold(self) -> None:
        """Start recording (a signal pending from before is delivered first, as usual)."""
        if self._before is not None or threading.current_thread() is not threading.main_thread():
            return
        before: dict[int, Any] = {}
        try:
            for s in self._SIGNALS:
                before[s] = signal.signal(s, self._record)
        except BaseException:  # a pending signal's handler raised: undo what was swapped
            for s, h in before.items():
                signal.signal(s, h)
            raise
        self._before = before

    def release(self) -> None:
        """Restore the previous handlers, then deliver each signal recorded meanwhile."""
        if self._before is None:
            return
        before, self._before = self._before, None
        for s, h in before.items():
            signal.signal(s, h)
        caught, self._caught = self._caught, []
        for s in dict.fromkeys(caught):
            signal.raise_signal(s)


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM held back for the body (see :class:`_SignalsHeld`): for a swap of
    folders that must not stop halfway. What arrived meanwhile is delivered on leaving."""
    held = _SignalsHeld()
    held.hold()
    try:
        yield
    finally:
        held.release()


def _take_lock(lock: Path, final: Path) -> int:
    """Open and lock ``lock`` (``final``'s lock file, created if absent) and return its
    descriptor; refused with exit 2 while another process holds it."""
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise UserInputError(f"--out {str(final)!r} is being written by another run now"
                                 " (it holds the lock): wait for it, or choose another folder"
                                 ) from None
        try:
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:  # its last holder removed it after we opened it
            same = False
        if same:
            return fd
        os.close(fd)


@contextlib.contextmanager
def out_lock(final: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``final`` (a ``.NAME.lock`` file beside it, released when the
    process ends however it ends); a second holder is refused with exit 2. Parent folders it
    had to create are removed again if they are still empty when it ends. Signals are held
    while the lock file is made and while it is removed, so an interruption at any moment
    leaves neither the file nor the folders behind."""
    held = _SignalsHeld()
    lock = final.parent / f".{final.name}.lock"
    created: list[Path] = []
    fd: int | None = None
    try:
        held.hold()
        created = [d for d in (final.parent, *final.parent.parents) if not d.exists()]
        final.parent.mkdir(parents=True, exist_ok=True)
        fd = _take_lock(lock, final)
        held.release()  # a signal that came meanwhile is raised here, inside the try
        yield
    finally:
        try:
            held.hold()  # may raise for a signal pending from before: clean up all the same
        finally:
            try:
                if fd is not None:
                    with contextlib.suppress(FileNotFoundError):
                        os.unlink(lock)
                    os.close(fd)
                _remove_empty(created)
            finally:
                held.release()


def _remove_empty(created: list[Path]) -> None:
    """Remove the folders a run created, innermost first, stopping at the first not empty."""
    for d in created:
        try:
            d.rmdir()
        except OSError:
            break


def write_provenance(folder: Path, config: Mapping[str, Any], seed: int,
                     command: list[str] | None = None) -> None:
    """What made a run: ``config.toml`` (resolved), ``seed.txt``, ``versions.json`` and
    ``command.json``, written into ``folder``, and the marker that says this tool wrote it."""
    argv = command if command is not None else sys.argv
    marker = {"written_by": "mfaoi", "argv": argv}
    if current_command() is not None:  # who may replace it with --overwrite
        marker["command"] = current_command()
    write_json(folder / MARKER, marker)
    write_text(folder / "config.toml", dumps_toml(config))
    write_text(folder / "seed.txt", f"{seed}\n")
    write_json(folder / "versions.json", package_versions())
    write_json(folder / "command.json", {"argv": argv})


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
        held = _SignalsHeld()  # so no interruption falls between mkdtemp and the try
        stage: Path | None = None
        try:
            held.hold()
            stage = make_temp_dir(final.parent, f".{final.name}.partial-")
            held.release()  # a signal that came meanwhile is raised here, inside the try
            write_provenance(stage, config, seed, command)
            yield stage
            install_folder(stage, final, overwrite)  # holds signals for the swap itself
        except BaseException:
            if stage is not None:
                shutil.rmtree(stage, ignore_errors=True)  # nothing left once it is installed
            raise
        finally:
            held.release()
