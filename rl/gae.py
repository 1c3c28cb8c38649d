"""Generalised advantage estimation (Schulman et al. 2016) over a time-major rollout."""

from __future__ import annotations

import torch


def gae(rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor,
        last_value: torch.Tensor, gamma: float, lam: float,
        ) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and returns (value targets) for a rollout of T steps.

    rewards, values, dones: (T, ...); ``dones[t]`` is true when the episode ended after step t
    (then nothing is bootstrapped across it); last_value: (...) the value of the state after the
    last step (ignored where ``dones[-1]``). Returns (advantages, returns), each (T, ...).
    """
    steps = rewards.shape[0]
    adv = torch.zeros_like(values)
    running = torch.zeros_like(last_value)
    next_value = last_value
    for t in reversed(range(steps)):
        nonterminal = 1.0 - dones[t].to(values.dtype)
        delta = rewards[t] + gamma * next_value * nonterminal - values[t]
        running = delta + gamma * lam * nonterminal * running
        adv[t] = running
        next_value = values[t]
    return adv, adv + values
