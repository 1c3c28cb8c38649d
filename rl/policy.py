"""The two interfaces of the swarm's methods: a :class:`Policy` (every controller: heuristics,
MF-HPPO, MADQN, the MFG policy) acts for all UAVs of B batched episodes at once; a
:class:`Trainer` (every learner: :class:`rl.mfhppo.PPOTrainer`, :class:`rl.madqn.DQNTrainer`)
is what the training driver :func:`rl.training.train` runs and checkpoints. The registry of
methods is :mod:`rl.methods`."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from rl.core import SwarmCore


class Policy(Protocol):
    """A controller of the whole swarm in every episode of a :class:`SwarmCore` batch.

    ``reset`` is called after ``core.reset`` at each episode start, with the policy's own
    generator (separate from the environment's, so policies share common random numbers);
    ``act`` returns (heading rad, speed m/s, sensor index), each of shape (B, I).
    """

    name: str

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None:
        """Start an episode of every batch element; ``rng`` is the policy's own generator."""

    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """This slot's (heading rad, speed m/s, sensor index), each (B, I)."""


class Trainer(Protocol):
    """A learner as the training driver sees it: one ``iterate()`` is a rollout and an
    update of ``episodes_per_iteration`` episodes and returns that iteration's metrics row;
    ``state_dict``/``load_state_dict`` hold everything a resumed run needs (plain data and
    tensors only, so a checkpoint loads with ``weights_only=True``); ``weights`` are the
    trained network's, what ``policy.pt`` stores; ``policy`` acts with them."""

    episodes_done: int

    @property
    def episodes_per_iteration(self) -> int:
        """Episodes that one :meth:`iterate` simulates."""

    def iterate(self) -> dict[str, Any]:
        """One rollout and update; returns the iteration's metrics row."""

    def finish(self) -> Any:
        """The last step once the budget is trained, before the last checkpoint: what it
        found (a record with ``as_dict`` and ``sentence``, e.g. PPO's final check,
        rl/final_check.py), or None where there is no such step."""

    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed run needs, plain data and tensors only."""

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict`."""

    def weights(self) -> dict[str, Any]:
        """The trained network's weights, what ``policy.pt`` stores."""

    def policy(self, name: str) -> Policy:
        """The trained policy, acting as ``name``."""
