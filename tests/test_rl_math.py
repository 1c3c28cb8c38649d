"""PPO math: GAE against a hand-written loop, the hybrid distribution against
torch.distributions, and the PPO-clip objective's sign and clipping."""

import math

import pytest
import torch
from torch.distributions import Categorical, MultivariateNormal, Normal

from rl.distributions import HybridDistribution, to_env_action
from rl.gae import gae
from rl.ppo import normalise, ppo_clip_loss


def reference_gae(rewards, values, dones, last_value, gamma, lam):
    """Textbook scalar loop: delta_t = r_t + g V_{t+1} (1 - d_t) - V_t, A_t = sum (g l)^k."""
    steps = len(rewards)
    adv = [0.0] * steps
    for t in range(steps):
        total, discount = 0.0, 1.0
        for k in range(t, steps):
            v_next = last_value if k == steps - 1 else values[k + 1]
            delta = rewards[k] + gamma * v_next * (1.0 - dones[k]) - values[k]
            total += discount * delta
            if dones[k]:
                break
            discount *= gamma * lam
        adv[t] = total
    return adv


@pytest.mark.parametrize("gamma, lam", [(0.99, 0.95), (0.9, 1.0), (1.0, 0.0), (0.5, 0.7)])
def test_gae_matches_hand_written_loop(gamma, lam):
    g = torch.Generator().manual_seed(0)
    steps, width = 13, 5
    rewards = torch.randn(steps, width, generator=g, dtype=torch.float64)
    values = torch.randn(steps, width, generator=g, dtype=torch.float64)
    dones = torch.rand(steps, width, generator=g) < 0.2
    last = torch.randn(width, generator=g, dtype=torch.float64)
    adv, ret = gae(rewards, values, dones, last, gamma, lam)
    for w in range(width):
        ref = reference_gae(rewards[:, w].tolist(), values[:, w].tolist(),
                            dones[:, w].float().tolist(), float(last[w]), gamma, lam)
        assert adv[:, w].tolist() == pytest.approx(ref, rel=1e-12, abs=1e-12)
    assert torch.allclose(ret, adv + values)


def test_gae_lambda_one_is_discounted_return_minus_value():
    rewards = torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64)
    values = torch.tensor([0.5, -1.0, 2.0], dtype=torch.float64)
    dones = torch.tensor([False, False, True])
    adv, ret = gae(rewards, values, dones, torch.tensor(100.0, dtype=torch.float64), 0.9, 1.0)
    expected = torch.tensor([1 + 0.9 * 2 + 0.81 * 3, 2 + 0.9 * 3, 3.0], dtype=torch.float64)
    assert torch.allclose(ret, expected)  # the bootstrap value 100 is cut by the done


def _hybrid(shape=(3, 4), j=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    mean = torch.randn(*shape, 2, generator=g, dtype=torch.float64)
    log_std = 0.3 * torch.randn(*shape, 2, generator=g, dtype=torch.float64)
    logits = torch.randn(*shape, j, generator=g, dtype=torch.float64)
    return HybridDistribution(mean, log_std, logits)


def test_hybrid_log_prob_and_entropy_match_torch_distributions():
    d = _hybrid()
    u, sensor = d.sample(torch.Generator().manual_seed(1))
    mvn = MultivariateNormal(d.mean, scale_tril=torch.diag_embed(d.log_std.exp()))
    cat = Categorical(logits=d.logits)
    assert torch.allclose(d.log_prob(u, sensor), mvn.log_prob(u) + cat.log_prob(sensor))
    assert torch.allclose(d.log_prob_continuous(u), Normal(d.mean, d.log_std.exp())
                          .log_prob(u).sum(-1))
    assert torch.allclose(d.entropy("sum"), mvn.entropy() + cat.entropy())
    assert torch.allclose(d.entropy("product"), mvn.entropy() * cat.entropy())
    with pytest.raises(ValueError, match="unknown"):
        d.entropy("max")


def test_hybrid_sampling_follows_the_distribution():
    d = HybridDistribution(torch.tensor([[0.5, -1.0]]).expand(20000, 2),
                           torch.log(torch.tensor([0.2, 2.0])),
                           torch.log(torch.tensor([[0.1, 0.6, 0.3]])).expand(20000, 3))
    u, sensor = d.sample(torch.Generator().manual_seed(3))
    assert u.mean(0).tolist() == pytest.approx([0.5, -1.0], abs=0.05)
    assert u.std(0).tolist() == pytest.approx([0.2, 2.0], rel=0.03)
    freq = torch.bincount(sensor, minlength=3).double() / 20000
    assert freq.tolist() == pytest.approx([0.1, 0.6, 0.3], abs=0.015)
    mean_u, argmax = d.mode()
    assert torch.equal(mean_u, d.mean) and bool((argmax == 1).all())


def test_env_action_mapping():
    u = torch.tensor([[1.0, 0.0], [-0.5, 50.0], [0.25, -50.0]], dtype=torch.float64)
    heading, speed = to_env_action(u, 15.0)
    assert heading.tolist() == pytest.approx([math.pi, -math.pi / 2, math.pi / 4])
    assert speed.tolist() == pytest.approx([7.5, 15.0, 0.0], abs=1e-9)


def test_ppo_clip_sign_and_clipping():
    clip = 0.2
    logp_old = torch.zeros(4, dtype=torch.float64)
    ratio = torch.tensor([1.5, 0.5, 1.5, 0.5], dtype=torch.float64)
    adv = torch.tensor([1.0, 1.0, -1.0, -1.0], dtype=torch.float64)
    logp_new = ratio.log().requires_grad_(True)
    loss, stats = ppo_clip_loss(logp_new, logp_old, adv, clip)
    # A > 0: objective min(rA, clip(r)A) -> 1.2 for r = 1.5 (clipped), 0.5 for r = 0.5.
    # A < 0: -1.5 for r = 1.5 (unclipped, pessimistic), -0.8 for r = 0.5 (clipped).
    assert loss.tolist() == pytest.approx([-1.2, -0.5, 1.5, 0.8])
    loss.sum().backward()
    # Gradient flows only where the unclipped term is the minimum: samples 1 and 2.
    grad = logp_new.grad
    assert grad[0] == 0 and grad[3] == 0
    assert grad[1] < 0  # minimising the loss raises the probability of a good action
    assert grad[2] > 0  # and lowers that of a bad one
    assert stats.clip_fraction == pytest.approx(1.0)
    r = ratio
    assert stats.approx_kl == pytest.approx(float(((r - 1) - r.log()).mean()))


def test_ppo_clip_at_ratio_one_is_policy_gradient():
    logp = torch.randn(10, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    adv = torch.randn(10, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    new = logp.clone().requires_grad_(True)
    loss, stats = ppo_clip_loss(new, logp, adv, 0.2)
    loss.sum().backward()
    assert torch.allclose(new.grad, -adv)
    assert stats.approx_kl == 0.0 and stats.clip_fraction == 0.0


def test_normalise():
    x = torch.tensor([1.0, 2.0, 3.0, 6.0])
    y = normalise(x)
    assert float(y.mean()) == pytest.approx(0.0, abs=1e-6)
    assert float(y.std()) == pytest.approx(1.0, abs=1e-6)
