"""The ``mfaoi-compare`` and ``mfaoi-sweep`` console scripts: signals handled from their first
instruction, before the commands and their libraries load (:mod:`mfg.runs.startup`)."""

from __future__ import annotations

from mfg.runs.startup import launch


def mfaoi_compare() -> int:
    """``mfaoi-compare``: :func:`compare.cli.main` launched by
    :func:`mfg.runs.startup.launch`."""
    return launch("mfaoi-compare", "compare.cli")


def mfaoi_sweep() -> int:
    """``mfaoi-sweep``: :func:`compare.engine.cli.main` launched by
    :func:`mfg.runs.startup.launch`."""
    return launch("mfaoi-sweep", "compare.engine.cli")
