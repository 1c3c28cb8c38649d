"""The sweep's progress lines on stderr, prefixed with the command's name."""

from __future__ import annotations

import sys

from mfg.runs.progress import is_quiet

PROG = "mfaoi-sweep"


def say(text: str) -> None:
    """One progress line on stderr, prefixed ``mfaoi-sweep:`` (a warning even under
    ``--no-progress``, which silences the others)."""
    if is_quiet() and not text.startswith("warning"):
        return
    print(f"{PROG}: {text}", file=sys.stderr, flush=True)
