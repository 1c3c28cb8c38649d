"""The PPO-clip objective (Schulman et al. 2017) and its diagnostics."""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class ClipStats:
    """Per-minibatch diagnostics, as CleanRL logs them."""

    approx_kl: float  # E[(r - 1) - log r], the low-variance estimator of KL(old || new)
    clip_fraction: float  # share of samples whose ratio left [1 - eps, 1 + eps]


def ppo_clip_loss(logp_new: torch.Tensor, logp_old: torch.Tensor, advantages: torch.Tensor,
                  clip: float) -> tuple[torch.Tensor, ClipStats]:
    """Elementwise PPO-clip *loss* (to minimise): -min(r A, clip(r, 1 - eps, 1 + eps) A).

    Ratios come from log-probabilities of the sampled actions (never from probabilities).
    """
    log_ratio = logp_new - logp_old
    ratio = log_ratio.exp()
    loss = -torch.min(ratio * advantages, torch.clamp(ratio, 1.0 - clip, 1.0 + clip) * advantages)
    with torch.no_grad():
        stats = ClipStats(
            approx_kl=float(((ratio - 1.0) - log_ratio).mean()),
            clip_fraction=float(((ratio - 1.0).abs() > clip).float().mean()),
        )
    return loss, stats


def normalise(x: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Zero mean, unit std over all elements (per-minibatch advantage normalisation)."""
    if x.numel() < 2:
        return x - x.mean()
    return (x - x.mean()) / (x.std() + eps)
