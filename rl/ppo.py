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


class RunningMeanStd:
    """Running mean and variance of the critic's targets over every update so far (Chan et
    al.'s parallel update), for MAPPO's value normalisation: the critic predicts
    (return - mean) / std, and the rollout's values are de-normalised for GAE."""

    def __init__(self, eps: float = 1e-4) -> None:
        self.mean, self.var, self.count = 0.0, 1.0, eps

    def update(self, x: torch.Tensor) -> None:
        """Merge the batch ``x`` into the running mean and variance (parallel-variance formula)."""
        n = x.numel()
        mean, var = float(x.mean()), float(x.var(unbiased=False))
        delta, total = mean - self.mean, self.count + n
        self.mean += delta * n / total
        self.var = (self.var * self.count + var * n + delta * delta * self.count * n / total
                    ) / total
        self.count = total

    @property
    def std(self) -> float:
        """Running standard deviation, floored at 1e-4 (variance 1e-8)."""
        return max(self.var, 1e-8) ** 0.5

    def normalise(self, x: torch.Tensor) -> torch.Tensor:
        """(x - mean) / std."""
        return (x - self.mean) / self.std

    def denormalise(self, x: torch.Tensor) -> torch.Tensor:
        """x std + mean, the inverse of :meth:`normalise`."""
        return x * self.std + self.mean

    def state_dict(self) -> dict[str, float]:
        """Mean, variance and count as plain floats (for checkpoints)."""
        return {"mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, s: dict[str, float]) -> None:
        """Restore a :meth:`state_dict`."""
        self.mean, self.var, self.count = s["mean"], s["var"], s["count"]
