"""What keeps a results folder whole when a run is interrupted or raced: SIGINT and SIGTERM
held back while a file or folder is made or swapped (:func:`signals_held`), and the exclusive
lock a run holds on its ``--out`` (:func:`out_lock`)."""

from __future__ import annotations

import contextlib
import fcntl
import os
import signal
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mfg.runs.config import UserInputError


class SignalsHeld:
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
    """SIGINT and SIGTERM held back for the body (see :class:`SignalsHeld`): for a swap of
    folders that must not stop halfway. What arrived meanwhile is delivered on leaving."""
    held = SignalsHeld()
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
    held = SignalsHeld()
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
