"""The ``train-rl`` console script: signals handled from its first instruction, before
:mod:`rl.cli` and torch load (:mod:`mfg.runs.startup`)."""

from __future__ import annotations

from mfg.runs.startup import launch


def train_rl() -> int:
    return launch("train-rl", "rl.cli")
