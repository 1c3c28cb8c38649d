"""Progress on long work, the one helper every command uses: a tqdm bar on a terminal, and
plain lines at intervals anywhere else (``nohup``, a batch job, a log file, a pipe), where a
bar would either be hidden (tqdm's default off a terminal) or fill the log with carriage
returns.

A plain line says what runs, how far it got, how long it took and about how long is left::

    train-rl: train 40/120 ep (33%), 1 min 5 s elapsed, about 2 min 10 s left, training avg
    AoI 3.781 s this update, 7.412 s over the last 20 updates

It is printed every :data:`PLAIN_INTERVAL_S` seconds at most (``MFAOI_PROGRESS_INTERVAL_S``
overrides it; 0 prints every update), the first one an interval after the start, and a last
one when work that printed a line ends: work shorter than an interval prints nothing, so a
quick run (or a bad input found at once) keeps its output to its own lines.
"""

from __future__ import annotations

import math
import os
import sys
import time
from typing import IO, Any

PLAIN_INTERVAL_S = 15.0  # between plain lines: a log shows life without growing much
INTERVAL_ENV = "MFAOI_PROGRESS_INTERVAL_S"


_QUIET: list[bool] = [False]  # --no-progress: set by the command line for the whole run


def set_quiet(on: bool) -> None:
    """``--no-progress`` (True): :func:`progress` reports nothing and :func:`say` prints
    nothing, wherever in the command they are called."""
    _QUIET[0] = on


def is_quiet() -> bool:
    """Whether ``--no-progress`` is in force (:func:`set_quiet`)."""
    return _QUIET[0]


def plain_interval(default: float = PLAIN_INTERVAL_S) -> float:
    """Seconds between plain progress lines: :data:`INTERVAL_ENV`, else ``default``. A value
    that is not a finite number >= 0 is refused (one line, exit 2: every command checks it
    before any work), not read as the default, every update or never."""
    text = os.environ.get(INTERVAL_ENV)
    if text is None:
        return default
    try:
        seconds = float(text)
    except ValueError:
        seconds = math.nan
    if not (math.isfinite(seconds) and seconds >= 0):
        from mfg.runs.config import UserInputError

        raise UserInputError(f"{INTERVAL_ENV} = {text!r} is not allowed: the seconds between"
                             " progress lines, a finite number >= 0 (0: every update; no"
                             " lines at all: --no-progress)")
    return seconds


def duration(seconds: float) -> str:
    """``42 s``, ``3 min 5 s``, ``1 h 2 min``: a time a person reads at a glance."""
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60} s"
    return f"{s // 3600} h {s % 3600 // 60} min"


class Interval:
    """True from :meth:`due` at most every ``seconds``, the first time ``seconds`` after it
    was made."""

    def __init__(self, seconds: float | None = None) -> None:
        self.seconds = plain_interval() if seconds is None else seconds
        self.last = time.monotonic()

    def due(self) -> bool:
        now = time.monotonic()
        if now - self.last >= self.seconds:
            self.last = now
            return True
        return False


def is_terminal(stream: IO[str]) -> bool:
    isatty = getattr(stream, "isatty", None)
    return bool(isatty and isatty())


class PlainProgress:
    """tqdm's interface (``update``, ``set_postfix``, ``set_postfix_str``, ``close``, a
    context manager) writing plain lines at intervals instead of a bar."""

    def __init__(self, total: int | None, desc: str, unit: str, initial: int, file: IO[str],
                 prog: str | None, interval_s: float | None) -> None:
        self.total, self.desc, self.unit, self.n = total, desc, unit, initial
        self.file, self.prefix = file, f"{prog}: " if prog else ""
        self.start_n, self.start = initial, time.monotonic()
        self.interval = Interval(interval_s)
        self.postfix = ""
        self.closed = self.printed = False

    def _line(self, force: bool = False) -> None:
        if not (self.interval.due() or force):
            return
        self.printed = True
        elapsed = time.monotonic() - self.start
        if self.total:
            done = f"{self.n}/{self.total} {self.unit} ({100 * self.n / self.total:.0f}%)"
        else:
            done = f"{self.n} {self.unit}"
        text = f"{self.prefix}{self.desc} {done}, {duration(elapsed)} elapsed"
        rate = (self.n - self.start_n) / elapsed if elapsed > 0 else 0.0
        if self.total and rate > 0 and self.n < self.total:
            text += f", about {duration((self.total - self.n) / rate)} left"
        if self.postfix:
            text += f", {self.postfix}"
        print(text, file=self.file, flush=True)

    def update(self, n: int = 1) -> None:
        self.n += n
        self._line()

    def set_postfix(self, **values: Any) -> None:
        self.postfix = ", ".join(f"{k}={v}" for k, v in values.items())

    def set_postfix_str(self, text: str) -> None:
        self.postfix = text

    def close(self) -> None:
        """The last line, where the work printed one (the log shows that it ended)."""
        if not self.closed:
            self.closed = True
            if self.printed:
                self._line(force=True)

    def __enter__(self) -> PlainProgress:
        return self

    def __exit__(self, kind: object, *exc: object) -> None:
        if kind is not None:  # an error or Ctrl-C: its own message says what happened
            self.closed = True
        self.close()


class _Silent(PlainProgress):
    """``--no-progress``: the same interface, nothing printed."""

    def __init__(self) -> None:
        self.n, self.closed, self.printed = 0, False, False

    def update(self, n: int = 1) -> None:
        self.n += n

    def set_postfix(self, **values: Any) -> None:
        pass

    def set_postfix_str(self, text: str) -> None:
        pass

    def close(self) -> None:
        self.closed = True


def progress(total: int | None, desc: str, *, unit: str = "ep", initial: int = 0,
             enabled: bool = True, prog: str | None = None, file: IO[str] | None = None,
             interval_s: float | None = None) -> Any:
    """A progress reporter for ``total`` units of work (None: unknown): a tqdm bar when
    ``file`` (stderr by default) is a terminal, plain lines at intervals when it is not,
    nothing when ``enabled`` is false. ``prog`` prefixes the plain lines (the command)."""
    stream = file if file is not None else sys.stderr
    if not enabled or is_quiet():
        return _Silent()
    if is_terminal(stream):
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit=unit, initial=initial, file=stream)
    return PlainProgress(total, desc, unit, initial, stream, prog, interval_s)


def say(prog: str, text: str, file: IO[str] | None = None) -> None:
    """One progress line on stderr, prefixed with the command's name: the step that starts
    now, when it has no count to show (writing a page, computing distances); nothing under
    ``--no-progress``."""
    if is_quiet():
        return
    print(f"{prog}: {text}", file=file if file is not None else sys.stderr, flush=True)
