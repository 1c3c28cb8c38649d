"""The one parent-death rule for every supervised child (a sweep's cell, a seeds run): the
supervisor names itself in :data:`ENV` when it starts a child, and the child's
:func:`mfg.runs.commandline.run_command` calls :func:`end_with_parent`, which asks the kernel
(Linux) for a signal when that parent dies and then stops as Ctrl-C would (a learner writes
its checkpoint after its iteration). A parent killed without its clean-up (SIGKILL, a lost
terminal) so leaves no child working on behind a released lock, for the next sweep or seeds
run to delete under it."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
from collections.abc import Mapping

ENV = "MFAOI_SUPERVISOR_PID"  # set by the supervisor: the pid of the process that started us
_SIGNAL = signal.SIGUSR1  # not SIGTERM: the kernel may send it more than once (see below)


def child_env(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment of a supervised child: ``base`` (this process's) naming this process
    as the parent to outlive it not."""
    return {**(os.environ if base is None else base), ENV: str(os.getpid())}


def end_with_parent() -> None:
    """In a supervised child (:data:`ENV` set): stop as Ctrl-C would when the parent dies.

    The variable is removed at once, so that a child's own children are not taken for
    supervised ones of this process. The kernel sends the signal each time the child passes
    from a dying thread of the parent to another, so only the first one counts. A parent
    already gone (the pid no longer our parent, and no longer alive) stops us at once; a pid
    that is alive but not our parent means the variable came down from further up (through a
    program that is not ours), and the rule is not for us."""
    parent = os.environ.pop(ENV, None)
    if parent is None or not parent.isdigit() or not sys.platform.startswith("linux"):
        return
    if os.getppid() != int(parent) and _alive(int(parent)):
        return
    import ctypes

    fired: list[int] = []

    def parent_died(signum, frame) -> None:  # noqa: ARG001
        if fired:
            return
        fired.append(signum)
        handler = signal.getsignal(signal.SIGINT)
        if not callable(handler):
            raise KeyboardInterrupt
        handler(signal.SIGINT, frame)

    signal.signal(_SIGNAL, parent_died)
    pr_set_pdeathsig = 1
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, _SIGNAL)
    if os.getppid() != int(parent):  # it died before the request was made
        parent_died(_SIGNAL, None)


def _alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (signal 0 checks without sending anything)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, another user's
        return True
    return True
