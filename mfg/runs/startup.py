"""The first instructions of every command, before its heavy imports (numpy, torch, scipy,
matplotlib take seconds to load on a busy machine): Ctrl-C and SIGTERM stop it cleanly from
the first instruction to the last (one line, exit 130), ``--version`` answers without
loading the command at all, and a signal that comes once the command's results folder is in
place leaves the exit code 0 (the results are complete).

This module imports only the standard library: it is what the console scripts load first
(``mfg.entry``, ``rl.entry``, ``compare.entry``)."""

from __future__ import annotations

import importlib
import signal
import sys
from collections.abc import Sequence

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
INTERRUPTED = 130  # the exit code of a run stopped by Ctrl-C or SIGTERM

_FINISHED: list[str] = []  # the results folder installed by this command, if any


def mark_finished(folder: object) -> None:
    """Say that the command's results folder is in place (complete): a signal seen from now
    on ends the command with exit code 0, since nothing it was asked for is missing."""
    _FINISHED[:] = [str(folder)]


def finished() -> str | None:
    """The results folder marked by :func:`mark_finished`, or None."""
    return _FINISHED[0] if _FINISHED else None


def reset_finished() -> None:
    """A new command starts (one process may run several, as the tests do)."""
    _FINISHED.clear()


def _stop(signum: int, frame: object) -> None:  # noqa: ARG001
    raise KeyboardInterrupt


def version_text(prog: str) -> str:
    """``PROG (mfaoi VERSION)``: what ``--version`` prints."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("mfaoi")
    except PackageNotFoundError:  # run from a checkout that was never installed
        v = "unknown (not installed)"
    return f"{prog} (mfaoi {v})"


def exit_code_after_signal(prog: str) -> int:
    """0 if the results were in place before the signal was seen, else 130, with one line."""
    if finished() is not None:
        return 0
    print(f"{prog}: interrupted", file=sys.stderr, flush=True)
    return INTERRUPTED


def launch(prog: str, module: str, argv: Sequence[str] | None = None) -> int:
    """Run ``module.main(argv)`` as the command ``prog``: stop signals handled before the
    module is imported, ``--version`` alone answered without importing it, and the signals
    ignored once the exit code is known (a late one would otherwise turn a finished run's
    exit code into -2 or -15 while the interpreter shuts down)."""
    for s in STOP_SIGNALS:
        signal.signal(s, _stop)
    args = list(sys.argv[1:] if argv is None else argv)
    code, returned = INTERRUPTED, False
    try:
        try:
            if args == ["--version"]:
                print(version_text(prog))
                code, returned = 0, True
            else:
                code = importlib.import_module(module).main(args)
                returned = True
        except KeyboardInterrupt:
            if not returned:  # a signal after main returned keeps main's exit code
                code = exit_code_after_signal(prog)
    except KeyboardInterrupt:  # a second signal while the first one's line was printed
        pass
    finally:
        for s in STOP_SIGNALS:
            signal.signal(s, signal.SIG_IGN)
    return code
