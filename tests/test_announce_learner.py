"""Announce-and-revise rounds of the learner (rl/announce.py, ``ppo.announce_rounds``): the
rounds make the announce heuristic's polls, the rollout stores every claim and its
log-probability, and the taker of a contested sensor is charged the displaced UAV's loss."""

import numpy as np
import pytest
import torch

from mfg.system.scenario import Scenario
from rl.announce import announce_and_revise
from rl.distributions import ConditionalHybridDistribution
from rl.heuristics import announce_schedule
from rl.mfhppo import PPOTrainer
from rl.train_config import PPOConfig

SC = Scenario(num_uavs=4, num_sensors=7, area=500.0, episode_slots=8, seed=2)


def test_deterministic_announce_with_max_weight_scores_is_the_announce_heuristic():
    """announce_and_revise on logits log(w_j p_ij), deterministic, makes the same polls as the
    hand-written announce rule (rl.heuristics.announce_schedule) for every round count."""
    rng = np.random.default_rng(0)
    b, n, j = 6, 8, 12
    weight = rng.uniform(1.0, 40.0, (b, j))
    link = rng.uniform(0.05, 1.0, (b, n, j))
    logits = torch.from_numpy(np.log(weight[:, None, :] * link)).permute(1, 0, 2)[None]
    dist = ConditionalHybridDistribution(logits, lambda s: torch.zeros(*s.shape, 2),
                                         torch.zeros(2, dtype=torch.float64))
    for rounds in (0, 1, 2, 4, n - 1):
        claims = announce_and_revise(dist, link, rounds, None, deterministic=True)
        sensor, mask = claims.sensor, claims.mask
        np.testing.assert_array_equal(sensor[0].T.numpy(),
                                      announce_schedule(weight[:, None, :] * link, link, rounds))
        if rounds == n - 1:  # enough rounds: every sensor polled by one UAV at most
            for row in sensor[0].T.numpy():
                assert len(set(row)) == n
        # The final sensor is never one its mask excluded.
        assert not mask.gather(-1, sensor[..., None]).any()


@pytest.mark.parametrize("announce_logp", ["claims", "final"])
def test_announce_rounds_in_training_store_the_masks_and_their_log_probs(announce_logp):
    """The rollout's log-probability is the masked last draw's ('final') plus, with 'claims',
    each lost claim's under the mask it was drawn with; a lost claim was open when drawn and
    is kept by another UAV afterwards (it is in the UAV's final mask)."""
    cfg = PPOConfig(encoder=8, hidden=12, lstm_hidden=10, announce_rounds=3, num_envs=2,
                    epochs=1, num_minibatches=1, announce_logp=announce_logp)
    trainer = PPOTrainer(SC, cfg, seed=0)
    roll, _ = trainer.collect()
    assert roll.mask is not None and roll.mask.shape == (*roll.sensor.shape, SC.num_sensors)
    assert roll.mask.any()  # some UAV lost a contested sensor and drew again
    with torch.no_grad():
        dist, _, _ = trainer.net(roll.obs, trainer.net.initial_state(2), roll.starts)
        logp = dist.masked(roll.mask).log_prob(roll.u, roll.sensor)
    if announce_logp == "final":
        assert roll.rejected is None and roll.rejected_mask is None
    else:
        lost = roll.rejected >= 0  # (T, I, B, R)
        assert lost.any() and roll.rejected.shape == (*roll.sensor.shape, 3)
        pick = roll.rejected.clamp(min=0)
        assert not roll.rejected_mask.gather(-1, pick[..., None])[..., 0][lost].any()
        assert roll.mask.gather(-1, pick)[lost].all()
        # by hand: log softmax of the logits with the claim's mask, summed over the rounds
        masked = dist.logits[..., None, :].masked_fill(roll.rejected_mask, -1e9)
        each = masked.log_softmax(-1).gather(-1, pick[..., None])[..., 0]
        logp = logp + torch.where(lost, each, torch.zeros_like(each)).sum(-1)
    torch.testing.assert_close(logp, roll.logp)
    trainer.advantages(roll)
    assert np.isfinite(trainer.update(roll)["pg_loss"])


def test_displacement_charge_is_the_beaten_claimers_loss():
    """The keeper of a contested sensor pays what the best-linked claimer it beat loses by its
    second choice (w of the contested sensor less w of its final one); uncontested claims and
    the losers pay nothing; a three-way contest charges the runner-up's loss only."""
    from rl.announce import displacement_charge

    link = np.array([[[0.9, 0.5, 0.1, 0.3], [0.8, 0.6, 0.2, 0.3], [0.1, 0.1, 0.9, 0.3],
                      [0.7, 0.1, 0.1, 0.4]]])
    weight = link * np.array([10.0, 5.0, 1.0, 2.0])  # p_ij (A_j - S_j)
    first = np.array([[0, 0, 2, 0]])  # sensor 0 claimed by UAVs 0 (0.9), 1 (0.8), 3 (0.7)
    final = np.array([[0, 1, 2, 3]])
    charge = displacement_charge((first,), link, weight, final)
    np.testing.assert_allclose(charge, [[8.0 - 3.0, 0.0, 0.0, 0.0]])
    # a second round in which UAV 3 beats UAV 1 on sensor 1: UAV 3 is charged 1's loss there
    second = np.array([[0, 1, 2, 1]])
    link2 = link.copy()
    link2[0, 3, 1] = 0.7
    weight2 = link2 * np.array([10.0, 5.0, 1.0, 2.0])
    final2 = np.array([[0, 3, 2, 1]])
    charge2 = displacement_charge((first, second), link2, weight2, final2)
    np.testing.assert_allclose(charge2, [[8.0 - 0.6, 0.0, 0.0, 3.0 - 0.6]])
    assert not displacement_charge((), link, weight, final).any()  # no contest, no charge


def test_the_displacement_charge_is_taken_off_the_difference_reward_only(monkeypatch):
    """With announce_charge the rollout's rewards are the uncharged ones less each slot's
    charge (same seed: the charge changes no draw of the first rollout); reward = team is
    never charged (the team's cost holds the displaced UAV's loss already)."""
    import rl.ppo_policy as ppo_policy
    from rl.announce import displacement_charge

    seen: list[np.ndarray] = []

    def recording(*args):
        seen.append(displacement_charge(*args))
        return seen[-1]

    monkeypatch.setattr(ppo_policy, "displacement_charge", recording)
    rolls = {}
    for reward in ("difference", "team"):
        for charge in (False, True):
            cfg = PPOConfig(encoder=8, hidden=12, lstm_hidden=10, announce_rounds=3,
                            num_envs=2, num_minibatches=1, reward=reward,
                            announce_charge=charge)
            seen.clear()
            rolls[reward, charge] = (PPOTrainer(SC, cfg, seed=0).collect()[0], list(seen))
    plain, charged = rolls["difference", False][0], rolls["difference", True][0]
    torch.testing.assert_close(charged.sensor, plain.sensor)
    charges = torch.from_numpy(np.stack(rolls["difference", True][1])).transpose(1, 2)
    assert charges.abs().sum() > 0  # some UAV took a contested sensor
    torch.testing.assert_close(plain.reward - charged.reward, charges.float())
    assert not rolls["team", True][1]
    torch.testing.assert_close(rolls["team", True][0].reward, rolls["team", False][0].reward)
