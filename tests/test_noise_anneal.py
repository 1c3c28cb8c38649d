"""Annealing the continuous head's noise (``ppo.log_std_decay``, issue 22): before each rollout
the log-std of heading and speed is capped at its initial value minus the decay times the
share of ``log_std_decay_episodes`` done, so every rollout acts with (and records the
log-probabilities of) the capped policy; off by default."""

from __future__ import annotations

import pytest
import torch

from mfg.runs.config import UserInputError
from mfg.system.scenario import Scenario
from rl.mfhppo import PPOTrainer
from rl.train_config import PPOConfig

torch.set_num_threads(1)
SC = Scenario(num_uavs=3, num_sensors=6, area=500.0, episode_slots=8, seed=1)
NET = dict(encoder=8, hidden=16, lstm_hidden=16, num_envs=4, num_minibatches=2,
           heading_log_std=-1.0, init_log_std=-0.5)
START = torch.tensor([-1.0, -0.5])


def _log_std_at_each_rollout(trainer: PPOTrainer, iterations: int) -> list[torch.Tensor]:
    seen: list[torch.Tensor] = []
    collect = trainer.collect

    def recording_collect():
        seen.append(trainer.net.log_std.detach().clone())
        return collect()

    trainer.collect = recording_collect
    for _ in range(iterations):
        trainer.iterate()
    return seen


def test_each_rollout_acts_under_the_annealed_cap():
    """Decay 2 over 8 episodes, 4 per rollout: the caps are START, START - 1, START - 2, and
    stay there; each rollout's log-std is at or below its cap, the cap reached where the
    update would have raised it or left it above."""
    trainer = PPOTrainer(SC, PPOConfig(**NET, log_std_decay=2.0, log_std_decay_episodes=8), 0)
    seen = _log_std_at_each_rollout(trainer, 4)
    for log_std, cap in zip(seen, (START, START - 1.0, START - 2.0, START - 2.0), strict=True):
        assert bool((log_std <= cap + 1e-6).all()), (log_std, cap)
    torch.testing.assert_close(seen[1], START - 1.0)  # the update moved it by far less than 1
    torch.testing.assert_close(seen[2], START - 2.0)


def test_no_decay_learns_the_noise_freely():
    """Off (the default): the rollouts see the log-std the updates left, never capped."""
    plain = PPOTrainer(SC, PPOConfig(**NET), 0)
    seen = _log_std_at_each_rollout(plain, 3)
    torch.testing.assert_close(seen[0], START)
    assert not torch.equal(seen[2], START)  # the updates moved it
    assert bool((seen[2] > START - 0.5).all())  # and by far less than any cap above


def test_a_negative_decay_is_refused():
    with pytest.raises(UserInputError, match="log_std_decay"):
        PPOConfig(log_std_decay=-1.0)
