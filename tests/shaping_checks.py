"""A check two test files share: potential-based reward shaping telescopes over an episode."""

import numpy as np
import torch


def assert_shaping_telescopes(plain, shaped, phi0: np.ndarray, weight: float, gamma: float,
                              slots: int) -> None:
    """Roll out ``plain`` and ``shaped`` (two trainers on the same seed, the second with a
    potential-based shaping of ``weight``) and check that they act alike and that the shaped
    rewards add, discounted over the episode, exactly −weight · Φ(first state) (``phi0``,
    (I, B)): the shaping term γΦ(s') − Φ(s) telescopes and the last potential is zero."""
    r0, _ = plain.collect()
    r1, _ = shaped.collect()
    torch.testing.assert_close(r1.sensor, r0.sensor)
    discount = gamma ** torch.arange(slots, dtype=torch.float64)[:, None, None]
    extra = ((r1.reward - r0.reward).double() * discount).sum(0)
    torch.testing.assert_close(extra, torch.from_numpy(-weight * phi0), rtol=1e-4, atol=1e-5)
