"""In-slot coordination of the learners through the paper's beacons (``ppo.announce_rounds``):
announce-and-revise rounds on a policy's sensor distribution, and the log-probability of the
claims a UAV lost in them (``ppo.announce_logp = claims``).

Why the lost claims enter PPO's log-probability: a UAV's action in a slot is the whole
sequence of its claims, the masks between them what it observed of the others' claims. With
the last draw's log-probability only (``final``), a claim that lost to a better link carries no
gradient whatever it cost the slot, so nothing stops the policy, pushed by its entropy bonus,
from spreading onto sensors it will lose (docs/rl.md, "In-slot coordination").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from rl.heuristics import resolve_claims


@dataclass(frozen=True)
class Claims:
    """What one slot's announce-and-revise rounds leave, per UAV (one time step, agent axis
    second): the final ``sensor`` (1, I, B) and the ``mask`` (1, I, B, J) of the sensors
    excluded from its draw; the claims that lost a contest earlier in the slot, ``rejected``
    (1, I, B, R) (-1 where the UAV kept its claim that round), each drawn under
    ``rejected_mask`` (1, I, B, R, J); ``resolved``, the (B, I) claims of each round that was
    resolved (a contested sensor kept by its best link, the other claimers drawing again)."""

    sensor: torch.Tensor
    mask: torch.Tensor
    rejected: torch.Tensor
    rejected_mask: torch.Tensor
    resolved: tuple[np.ndarray, ...] = ()


def rejected_log_prob(logits: torch.Tensor, rejected: torch.Tensor,
                      rejected_mask: torch.Tensor) -> torch.Tensor:
    """(...) the summed log-probabilities of a slot's rejected claims under the masks they
    were drawn with (0 where there are none): with the final draw's, the log-probability of
    every claim the UAV made in the slot. ``logits`` (..., J) unmasked, ``rejected`` (..., R),
    masks (..., R, J)."""
    masked = logits.unsqueeze(-2).masked_fill(rejected_mask, -1e9).log_softmax(-1)
    lp = masked.gather(-1, rejected.clamp(min=0).unsqueeze(-1)).squeeze(-1)
    return torch.where(rejected >= 0, lp, torch.zeros_like(lp)).sum(-1)


def announce_and_revise(dist, link: np.ndarray, rounds: int, gen: torch.Generator | None,
                        deterministic: bool) -> Claims:
    """The paper's beacons as a protocol inside the slot: every UAV draws (or, deterministic,
    takes the most likely) sensor from its policy and announces it; in each of ``rounds``
    rounds a contested sensor stays with the claimer of the best link
    (:func:`rl.heuristics.resolve_claims`) and every other claimer draws again from its policy
    with the kept sensors excluded. Returns the :class:`Claims`: the final sensors, the mask
    of each UAV's last draw (the final sensor's log-probability is that of the masked policy:
    the mask is part of what the UAV observed) and the claims it lost before."""
    logits = dist.logits  # (1, I, B, J)
    mask = torch.zeros(logits.shape, dtype=torch.bool)
    rejected = torch.full((*logits.shape[:-1], rounds), -1, dtype=torch.int64)
    rejected_mask = torch.zeros((*logits.shape[:-1], rounds, logits.shape[-1]),
                                dtype=torch.bool)

    def draw(m: torch.Tensor) -> torch.Tensor:
        d = dist.masked(m)
        return d.logits.argmax(-1) if deterministic else d.sample_sensor(gen)

    claim = draw(mask)
    resolved = []
    for r in range(rounds):
        loser, kept = resolve_claims(claim[0].T.numpy(), link)  # (B, I), (B, J)
        loser &= ~kept.all(axis=1)[:, None]  # with nothing left to take, keep the claim
        if not loser.any():
            break
        resolved.append(claim[0].T.numpy())
        lose = torch.from_numpy(loser.T)[None]  # (1, I, B)
        rejected[..., r] = torch.where(lose, claim, -1)
        rejected_mask[..., r, :] = mask & lose[..., None]  # the mask this claim was drawn with
        mask = torch.where(lose[..., None], torch.from_numpy(kept)[None, None], mask)
        claim = torch.where(lose, draw(mask), claim)
    return Claims(claim, mask, rejected, rejected_mask, tuple(resolved))


def contests(claim: np.ndarray, link: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One round's claims ``claim`` (B, I) with links ``link`` (B, I, J): ``claimed`` (B, I, J)
    (UAV i claims sensor j), the ``winner`` (B, J) of each sensor (the best-linked claimer, as
    :func:`rl.heuristics.resolve_claims` keeps it; ties: lower index) and whether it is
    ``contested`` (B, J), claimed by two or more."""
    claimed = claim[..., None] == np.arange(link.shape[2])
    winner = np.where(claimed, link, -np.inf).argmax(axis=1)
    return claimed, winner, claimed.sum(axis=1) >= 2


def displacement_charge(resolved: tuple[np.ndarray, ...], link: np.ndarray,
                        weight: np.ndarray, final: np.ndarray) -> np.ndarray:
    """(B, I) what each UAV's won contests cost the UAVs it displaced, in the units of
    ``weight`` (B, I, J) (the expected age a poll removes, p_ij (A_j - S_j) / scale): in every
    resolved round, the keeper of a contested sensor k is charged w_mk - w_m,final(m) of the
    best-linked claimer m it beat (what m would have had without it, less what m ended with:
    negative when m ended better). Without it the one-slot difference reward credits a UAV that
    takes another's sensor in the rounds with the whole delivery and charges it nothing for the
    other's second choice, so stealing pays the thief; with it a UAV's reward is its delivery
    less the displaced UAV's loss, its difference to the slot up to the cascade of later
    revisions. ``resolved``: :attr:`Claims.resolved`; ``link`` (B, I, J); ``final`` (B, I)."""
    b, n, j = link.shape
    charge = np.zeros((b, n))
    rows = np.arange(b)[:, None]
    own = np.take_along_axis(weight, final[..., None], axis=-1)[..., 0]  # (B, I)
    for claim in resolved:
        claimed, winner, contested = contests(claim, link)  # (B, I, J), (B, J), (B, J)
        score = np.where(claimed, link, -np.inf)
        np.put_along_axis(score, winner[:, None, :], -np.inf, axis=1)
        second = score.argmax(axis=1)  # (B, J) the best-linked claimer beaten
        loss = weight[rows, second, np.arange(j)] - own[rows, second]  # (B, J)
        bb, kk = np.nonzero(contested)
        np.add.at(charge, (bb, winner[bb, kk]), loss[bb, kk])
    return charge
