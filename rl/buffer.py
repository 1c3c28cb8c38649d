"""Typed rollout containers of the PPO learners and their cutting into training sequences."""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch


@dataclass
class Rollout:
    """One rollout: T slots of B parallel episodes of I agents, time-major, agent axis second.

    ``h``/``c`` are the LSTM states *before* each step, as recorded while acting, so a training
    sequence starting at step t resumes exactly from the state the policy had there.
    """

    obs: torch.Tensor  # (T, I, B, obs_dim)
    u: torch.Tensor  # (T, I, B, 2) raw continuous actions
    sensor: torch.Tensor  # (T, I, B) int64
    logp: torch.Tensor  # (T, I, B) hybrid log-probability under the acting policy
    value: torch.Tensor  # (T, I, B)
    reward: torch.Tensor  # (T, I, B) per-UAV reward (difference or the team's -cost / scale)
    starts: torch.Tensor  # (T, B) bool: an episode begins at this step
    h: torch.Tensor  # (T, I, B, H)
    c: torch.Tensor  # (T, I, B, H)
    advantages: torch.Tensor | None = None  # (T, I, B)
    returns: torch.Tensor | None = None  # (T, I, B)
    mask: torch.Tensor | None = None  # (T, I, B, J) bool: sensors excluded from the draw
    # announce rounds with ppo.announce_logp = claims: the claims lost earlier in each slot
    rejected: torch.Tensor | None = None  # (T, I, B, R) int64, -1: none that round
    rejected_mask: torch.Tensor | None = None  # (T, I, B, R, J) bool: each one's mask
    # ppo.guide_filter = episode: 1 where the guide's KL applies (the teacher did better)
    guide_weight: torch.Tensor | None = None  # (T, I, B)
    # a teacher whose targets are its recorded actions (rl.guide.LookaheadGuide)
    teacher: torch.Tensor | None = None  # (T, I, B, J + 3)


@dataclass
class Sequences:
    """The rollout cut into S = B * T / L sequences of L slots: tensors (L, I, S, ...), the
    states ``h0``/``c0`` (I, S, H) recorded at each sequence's first step."""

    obs: torch.Tensor
    u: torch.Tensor
    sensor: torch.Tensor
    logp: torch.Tensor
    value: torch.Tensor
    advantages: torch.Tensor
    returns: torch.Tensor
    starts: torch.Tensor  # (L, S)
    h0: torch.Tensor
    c0: torch.Tensor
    mask: torch.Tensor | None = None
    rejected: torch.Tensor | None = None
    rejected_mask: torch.Tensor | None = None
    guide_weight: torch.Tensor | None = None
    teacher: torch.Tensor | None = None

    @property
    def count(self) -> int:
        """Number of training sequences (the batch axis of the recorded start states)."""
        return self.h0.shape[1]

    def select(self, idx: torch.Tensor) -> Sequences:
        """The sequences ``idx`` (a minibatch)."""
        out = {}
        for f in fields(self):
            t = getattr(self, f.name)
            if t is None:
                out[f.name] = None
                continue
            dim = 1 if f.name in ("starts", "h0", "c0") else 2
            out[f.name] = t.index_select(dim, idx)
        return Sequences(**out)


def to_sequences(r: Rollout, seq_len: int) -> Sequences:
    """Cut (T, I, B, ...) into (L, I, K*B, ...) with K = T / L; sequence s = k * B + b."""
    steps, agents, batch = r.sensor.shape
    if steps % seq_len:
        raise ValueError(f"seq_len {seq_len} does not divide the rollout length {steps}")
    k = steps // seq_len

    def cut(t: torch.Tensor) -> torch.Tensor:  # (T, I, B, *rest) -> (L, I, K*B, *rest)
        rest = t.shape[3:]
        t = t.reshape(k, seq_len, agents, batch, *rest)
        t = t.permute(1, 2, 0, 3, *range(4, 4 + len(rest)))
        return t.reshape(seq_len, agents, k * batch, *rest)

    starts = r.starts.reshape(k, seq_len, batch).permute(1, 0, 2).reshape(seq_len, k * batch)
    first = torch.arange(k) * seq_len

    def state0(t: torch.Tensor) -> torch.Tensor:  # (T, I, B, H) -> (I, K*B, H)
        return t[first].permute(1, 0, 2, 3).reshape(agents, k * batch, -1)

    return Sequences(obs=cut(r.obs), u=cut(r.u), sensor=cut(r.sensor), logp=cut(r.logp),
                     value=cut(r.value), advantages=cut(r.advantages), returns=cut(r.returns),
                     starts=starts, h0=state0(r.h), c0=state0(r.c),
                     **{k: None if getattr(r, k) is None else cut(getattr(r, k))
                        for k in ("mask", "rejected", "rejected_mask", "guide_weight",
                                  "teacher")})
