"""The ``train-rl`` console script: signals handled from its first instruction, before
:mod:`rl.cli` and torch load (:mod:`mfg.runs.startup`)."""

from __future__ import annotations

from mfg.runs.startup import launch


def train_rl() -> int:
    """``train-rl``: :func:`rl.cli.main` launched by :func:`mfg.runs.startup.launch`."""
    return launch("train-rl", "rl.cli")
