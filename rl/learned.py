"""Loading a trained policy from a ``train-rl`` results folder as a :class:`rl.policy.Policy`,
so one evaluation function (and ``compare/``) runs it beside the heuristics. Each learner's
policy class lives beside its trainer (:mod:`rl.mfhppo`, :mod:`rl.madqn`); the registry
:mod:`rl.methods` says which one restores a file."""

from __future__ import annotations

from pathlib import Path

from mfg.runs.config import UserInputError, from_mapping
from mfg.system.scenario import Scenario
from rl.checkpoint import load_checkpoint
from rl.indices import LEGACY_WEIGHT
from rl.methods import LEARNERS, learner
from rl.policy import Policy

POLICY_FILE = "policy.pt"


def load_policy(folder: str | Path, deterministic: bool | None = None
                ) -> tuple[Policy, Scenario]:
    """(policy, scenario) of a finished ``train-rl`` learner run, from its ``policy.pt``.

    ``deterministic`` overrides the PPO config's ``deterministic_eval`` when given."""
    path = Path(folder) / POLICY_FILE
    if not path.is_file():
        raise UserInputError(f"{str(folder)!r} holds no trained policy ({POLICY_FILE})")
    saved = load_checkpoint(path, ("algo", "scenario", "config", "weights"))
    scenario = from_mapping(Scenario, saved["scenario"])
    if saved["algo"] not in LEARNERS:
        raise UserInputError(f"{str(path)!r} was written for algo {saved['algo']!r}: expected"
                             f" one of {', '.join(LEARNERS)}")
    restore = learner(saved["algo"]).restore_policy
    # the weight its assignment features were trained with (files before the weights: linear)
    weight = saved.get("matching_weight", LEGACY_WEIGHT)
    return restore(saved["algo"], scenario, saved["config"], saved["weights"],
                   deterministic, weight), scenario
