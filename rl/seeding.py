"""The seeding block of every learner: one seed, three independent streams."""

from __future__ import annotations

import numpy as np
import torch


def torch_seed(ss: np.random.SeedSequence) -> int:
    """A non-negative 63-bit seed for torch from a SeedSequence."""
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


def trainer_streams(seed: int, algo_tag: int) -> tuple[np.random.Generator, torch.Generator]:
    """(episodes' Generator, action-sampling torch.Generator) for a learner's ``seed``; seeds
    torch's global generator, which initialises the weights, from the second stream. The tag
    keeps the algorithms' streams apart for the same seed."""
    env_ss, init_ss, act_ss = np.random.SeedSequence([seed, algo_tag]).spawn(3)
    torch.manual_seed(torch_seed(init_ss))
    return np.random.default_rng(env_ss), torch.Generator().manual_seed(torch_seed(act_ss))
