"""The hybrid action distribution of MF-HPPO: a diagonal multivariate normal over the raw
continuous action (heading, speed) and a categorical over the J sensors, independent given the
state, so the hybrid log-probability is the sum of both heads' (paper eq. 36: the product of the
two probabilities).

The continuous head samples an unbounded raw action u = (u_h, u_s); the environment receives
heading = pi * u_h (any real angle is valid, so no squashing is needed) and
speed = v_max * sigmoid(u_s) in [0, v_max]. Log-probabilities and ratios are always those of the
stored raw u, so the PPO ratio is consistent with what was sampled; the squashing is part of the
environment, not of the policy (no Jacobian term is needed for that reason).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from rl.train_config import ENTROPY_MODES

_LOG_2PI_E = math.log(2.0 * math.pi * math.e)


def normal_log_prob(u: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """Log-density of a diagonal normal, summed over the last axis."""
    z = (u - mean) * torch.exp(-log_std)
    return (-0.5 * z * z - log_std - 0.5 * math.log(2.0 * math.pi)).sum(-1)


def combine_entropies(h_c: torch.Tensor, h_d: torch.Tensor, mode: str) -> torch.Tensor:
    """``sum``: H_c + H_d, the entropy of the joint (independent heads). ``product``:
    H_c * H_d, the paper's regulariser (§V-C); note that a Gaussian's differential entropy
    can be negative, where the product's gradient pushes the wrong way."""
    if mode == "sum":
        return h_c + h_d
    if mode == "product":
        return h_c * h_d
    raise ValueError(f"entropy mode {mode!r} is unknown: expected one of {ENTROPY_MODES}")


class _Entropies:
    """Entropies shared by both hybrid distributions (needs ``log_std`` and ``log_probs``)."""

    log_std: torch.Tensor
    log_probs: torch.Tensor

    def entropy_continuous(self) -> torch.Tensor:
        return (0.5 * _LOG_2PI_E + self.log_std).sum(-1)

    def entropy_discrete(self) -> torch.Tensor:
        return -(self.log_probs.exp() * self.log_probs).sum(-1)

    def entropy(self, mode: str = "sum") -> torch.Tensor:
        """Hybrid entropy by ``mode`` (:func:`combine_entropies`)."""
        return combine_entropies(self.entropy_continuous(), self.entropy_discrete(), mode)


@dataclass
class HybridDistribution(_Entropies):
    """Normal(mean, exp(log_std)) over u (..., 2) and Categorical(logits) over sensors (..., J)."""

    mean: torch.Tensor  # (..., 2)
    log_std: torch.Tensor  # broadcastable to mean
    logits: torch.Tensor  # (..., J), unnormalised

    def __post_init__(self) -> None:
        self.log_std = self.log_std.expand_as(self.mean)
        self.log_probs = torch.log_softmax(self.logits, dim=-1)

    def sample(self, generator: torch.Generator | None = None,
               ) -> tuple[torch.Tensor, torch.Tensor]:
        """(u (..., 2), sensor (...,) int64), drawn from ``generator``."""
        noise = torch.randn(self.mean.shape, generator=generator, dtype=self.mean.dtype)
        u = self.mean + self.log_std.exp() * noise
        probs = self.log_probs.exp().reshape(-1, self.logits.shape[-1])
        sensor = torch.multinomial(probs, 1, generator=generator).view(self.logits.shape[:-1])
        return u, sensor

    def mode(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The deterministic action: the Normal's mean and the most likely sensor."""
        return self.mean, self.logits.argmax(dim=-1)

    def log_prob_continuous(self, u: torch.Tensor) -> torch.Tensor:
        """Log-density of the raw continuous action ``u`` (heading, speed) under the normal head."""
        return normal_log_prob(u, self.mean, self.log_std)

    def log_prob_discrete(self, sensor: torch.Tensor) -> torch.Tensor:
        """Log-probability of choosing ``sensor`` under the categorical head."""
        return self.log_probs.gather(-1, sensor.unsqueeze(-1)).squeeze(-1)

    def log_prob(self, u: torch.Tensor, sensor: torch.Tensor) -> torch.Tensor:
        """Hybrid log-probability: log pi_c(u) + log pi_d(sensor)."""
        return self.log_prob_continuous(u) + self.log_prob_discrete(sensor)



def to_env_action(u: torch.Tensor, v_max: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Raw continuous action (..., 2) -> (heading rad, speed m/s in [0, v_max])."""
    return math.pi * u[..., 0], v_max * torch.sigmoid(u[..., 1])


class ConditionalHybridDistribution(_Entropies):
    """The sensor-centric agent's hybrid action: a categorical over the J sensors, then a
    diagonal normal over the raw continuous action u whose mean depends on the chosen sensor
    (``mean_given(sensor) -> (..., 2)``); state-independent log-std. The hybrid
    log-probability is log pi_d(j) + log pi_c(u | j), and the same interface as
    :class:`HybridDistribution` (its entropy of pi_c does not depend on j)."""

    def __init__(self, logits: torch.Tensor, mean_given, log_std: torch.Tensor) -> None:
        self.logits, self.mean_given, self.log_std = logits, mean_given, log_std
        self.log_probs = torch.log_softmax(logits, dim=-1)

    def sample_sensor(self, generator: torch.Generator | None = None) -> torch.Tensor:
        """Draw a sensor for every UAV and episode from the categorical head."""
        probs = self.log_probs.exp().reshape(-1, self.logits.shape[-1])
        return torch.multinomial(probs, 1, generator=generator).view(self.logits.shape[:-1])

    def sample_continuous(self, sensor: torch.Tensor,
                          generator: torch.Generator | None = None) -> torch.Tensor:
        """Draw the continuous action given the chosen ``sensor`` (its conditional mean plus
        Gaussian noise)."""
        mean = self.mean_given(sensor)
        noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
        return mean + self.log_std.exp() * noise

    def sample(self, generator: torch.Generator | None = None,
               ) -> tuple[torch.Tensor, torch.Tensor]:
        """Draw (continuous action, sensor): the sensor first, then the action given it."""
        sensor = self.sample_sensor(generator)
        return self.sample_continuous(sensor, generator), sensor

    def masked(self, mask: torch.Tensor) -> ConditionalHybridDistribution:
        """The same policy with the sensors where ``mask`` (..., J) is true excluded (a large
        negative logit, so their probability is 0 and the entropy stays finite)."""
        return ConditionalHybridDistribution(self.logits.masked_fill(mask, -1e9),
                                             self.mean_given, self.log_std)

    def mode(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The most likely sensor and the mean continuous action given it (deterministic
        evaluation)."""
        sensor = self.logits.argmax(dim=-1)
        return self.mean_given(sensor), sensor

    def log_prob_continuous(self, u: torch.Tensor, sensor: torch.Tensor) -> torch.Tensor:
        """Log-density of ``u`` under the normal whose mean depends on ``sensor``."""
        return normal_log_prob(u, self.mean_given(sensor), self.log_std)

    def log_prob_discrete(self, sensor: torch.Tensor) -> torch.Tensor:
        """Log-probability of choosing ``sensor``."""
        return self.log_probs.gather(-1, sensor.unsqueeze(-1)).squeeze(-1)

    def log_prob(self, u: torch.Tensor, sensor: torch.Tensor) -> torch.Tensor:
        """Log-probability of the hybrid action: log pi_d(sensor) + log pi_c(u | sensor)."""
        return self.log_prob_continuous(u, sensor) + self.log_prob_discrete(sensor)

