"""The policy interface every controller implements (heuristics, MF-HPPO, MADQN, the MFG policy):
one object acting for all UAVs of B batched episodes at once."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from rl.core import SwarmCore


class Policy(Protocol):
    """A controller of the whole swarm in every episode of a :class:`SwarmCore` batch.

    ``reset`` is called after ``core.reset`` at each episode start, with the policy's own
    generator (separate from the environment's, so policies share common random numbers);
    ``act`` returns (heading rad, speed m/s, sensor index), each of shape (B, I).
    """

    name: str

    def reset(self, core: SwarmCore, rng: np.random.Generator) -> None: ...

    def act(self, core: SwarmCore) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...
