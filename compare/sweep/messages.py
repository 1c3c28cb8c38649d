"""The sweep's progress lines on stderr, prefixed with the command's name."""

from __future__ import annotations

import sys

PROG = "mfaoi-sweep"


def say(text: str) -> None:
    """One progress line on stderr, prefixed ``mfaoi-sweep:``."""
    print(f"{PROG}: {text}", file=sys.stderr, flush=True)
