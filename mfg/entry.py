"""The ``solve-mfg`` console script: signals handled from its first instruction, before
:mod:`mfg.cli` and its numerical libraries load (:mod:`mfg.runs.startup`)."""

from __future__ import annotations

from mfg.runs.startup import launch


def solve_mfg() -> int:
    """``solve-mfg``: :func:`mfg.cli.main` launched by :func:`mfg.runs.startup.launch`."""
    return launch("solve-mfg", "mfg.cli")
