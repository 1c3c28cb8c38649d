"""The repaired MADQN's parts: the sensor-scoring Q head's permutation equivariance over the
sensors (and any J), the per-UAV rewards and float16 observations in the replay buffer, the
paper-literal flat ablation's round trip, checkpoints as plain data (weights_only=True), and
loading a policy saved before the sensor-centric MADQN."""

import io

import numpy as np
import pytest
import torch

from mfg.runs.config import to_mapping
from mfg.system.scenario import Scenario
from rl.checkpoint import save_checkpoint
from rl.core import SwarmCore
from rl.dqn_config import DQNConfig
from rl.learned import load_policy
from rl.madqn import DQNPolicy, DQNTrainer, SensorQNet, build_qnet, observe, q_at
from rl.networks import AgentMLP
from rl.sensor_obs import CONTEXT_FEATURES, SENSOR_FEATURES, obs_size

torch.set_num_threads(1)
TINY = Scenario(num_uavs=3, num_sensors=5, area=400.0, episode_slots=8, seed=1)
F, C = len(SENSOR_FEATURES), len(CONTEXT_FEATURES)


def _obs(j, shape=(3, 4), seed=0):
    gen = torch.Generator().manual_seed(seed)
    return torch.rand(*shape, j * F + C, generator=gen) * 2 - 1


def _permute_sensors(obs, perm, j):
    rows = obs[..., : j * F].unflatten(-1, (j, F))[..., perm, :]
    return torch.cat([rows.flatten(-2), obs[..., j * F:]], dim=-1)


def test_q_head_is_permutation_equivariant_over_sensors():
    torch.manual_seed(0)
    j = 7
    net = SensorQNet(j, encoder=8, hidden=16)
    obs = _obs(j)
    perm = torch.randperm(j, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        q = net(obs)
        q_perm = net(_permute_sensors(obs, perm, j))
    assert q.shape == (3, 4, j)
    torch.testing.assert_close(q_perm, q[..., perm], rtol=1e-5, atol=1e-6)
    # One set of weights across UAVs: a UAV's Q-values depend on its own observation only.
    with torch.no_grad():
        alone = net(obs[1:2])
    torch.testing.assert_close(alone, q[1:2], rtol=1e-5, atol=1e-6)
    # ... and across sensors: the same network scores a field with another J.
    with torch.no_grad():
        assert net(_obs(12)).shape == (3, 4, 12)


def test_observation_and_replay_hold_per_uav_rewards_and_float16_observations():
    cfg = DQNConfig(hidden=16, num_envs=2, learning_starts=10**6)
    tr = DQNTrainer(TINY, cfg, seed=0, episodes=4)
    core = SwarmCore(TINY, 2)
    core.reset(np.random.default_rng(0))
    assert observe(core, tr.q).shape == (TINY.num_uavs, 2, obs_size(TINY.num_sensors))
    tr.iterate()
    r = tr.replay
    slots = TINY.episode_slots * cfg.num_envs
    assert r.size == slots and r.obs.dtype == torch.float16
    assert r.reward.shape == (cfg.buffer_size, TINY.num_uavs)
    # Difference rewards: the age a UAV's delivery removed, never negative; they differ by UAV.
    rew = r.reward[:slots]
    assert (rew >= 0).all() and (rew > 0).any() and bool((rew != rew[:, :1]).any())
    team = DQNTrainer(TINY, DQNConfig(hidden=16, num_envs=2, learning_starts=10**6,
                                      reward="team"), seed=0, episodes=4)
    team.iterate()
    rew = team.replay.reward[:slots]
    assert (rew <= 0).all() and bool((rew == rew[:, :1]).all())  # every UAV gets -c(t)


def test_replay_stores_each_observation_once_and_returns_the_true_next_one():
    """Every sampled transition's next observation is the one added with it (the slot B
    places later, or the pending block), across the ring's wrap; at an episode's end, where
    the place holds the next episode's start, ``done`` is 1."""
    from rl.madqn import Replay

    agents, dim, block, slots = 2, 3, 3, 4
    replay = Replay.empty(10, agents, dim, block)  # 10 places: wraps in the second episode
    gen = torch.Generator().manual_seed(0)
    truth = {}
    for _episode in range(3):
        obs = torch.randint(0, 1000, (agents, block, dim), generator=gen).half()
        for t in range(slots):
            nxt = torch.randint(0, 1000, (agents, block, dim), generator=gen).half()
            reward = torch.rand(agents, block, generator=gen)
            replay.add(obs, torch.zeros(agents, block, dtype=torch.long), reward, nxt,
                       t == slots - 1)
            for b in range(block):
                truth[tuple(reward[:, b].tolist())] = (obs[:, b], nxt[:, b], t == slots - 1)
            obs = nxt if t < slots - 1 else torch.randint(0, 1000, (agents, block, dim),
                                                          generator=gen).half()
    assert replay.obs.numel() == 10 * agents * dim  # one copy of each observation
    o, _, r, n, d = replay.sample(400, gen)
    for k in range(400):
        obs, nxt, done = truth[tuple(r[:, k].tolist())]
        torch.testing.assert_close(o[:, k].float(), obs.float())
        assert float(d[k]) == float(done)
        if not done:
            torch.testing.assert_close(n[:, k].float(), nxt.float())


def _rows(tr, n):
    return [{k: v for k, v in tr.iterate().items() if k not in ("agent_steps_per_s", "seconds")}
            for _ in range(n)]


def test_flat_ablation_same_seed_and_plain_data_round_trip():
    def make(seed, arch):
        return DQNTrainer(TINY, DQNConfig(arch=arch, reward="team", double=False, hidden=16,
                                          num_envs=2, learning_starts=16, batch_size=8,
                                          target_update=3), seed, 12)

    for arch in ("flat", "sensor"):
        a, b = make(5, arch), make(5, arch)
        assert isinstance(a.q, AgentMLP if arch == "flat" else SensorQNet)
        first = _rows(a, 3)
        assert first == _rows(b, 3)
        c = make(7, arch)
        _rows(c, 1)
        buf = io.BytesIO()
        torch.save(a.state_dict(), buf)
        buf.seek(0)
        c.load_state_dict(torch.load(buf, weights_only=True))  # plain data only
        assert _rows(a, 2) == _rows(c, 2)


def test_policy_saved_before_the_sensor_centric_madqn_loads_as_flat(tmp_path):
    old = {k: v for k, v in to_mapping(DQNConfig(hidden=16)).items()
           if k not in ("arch", "reward", "double", "encoder")}
    q = build_qnet(TINY, DQNConfig(arch="flat", hidden=16))
    save_checkpoint(tmp_path / "policy.pt", {"algo": "madqn", "scenario": to_mapping(TINY),
                                             "config": old, "weights": q.state_dict()})
    policy, scenario = load_policy(tmp_path)
    assert isinstance(policy, DQNPolicy) and isinstance(policy.q, AgentMLP)
    core = SwarmCore(scenario, 2)
    core.reset(np.random.default_rng(0))
    policy.reset(core, np.random.default_rng(0))
    heading, speed, sensor = policy.act(core)
    assert sensor.shape == (2, TINY.num_uavs)


def test_gradient_step_split_over_groups_of_uavs_is_the_whole_steps():
    """``update_pairs`` only splits a gradient step over groups of UAVs (gradients added): one
    UAV per pass ends with the weights and losses of the whole replay minibatch at once."""
    def make(pairs):
        return DQNTrainer(TINY, DQNConfig(hidden=16, num_envs=2, learning_starts=16,
                                          batch_size=8, update_pairs=pairs), 5, 8)

    whole, split = make(10**9), make(1)
    assert len(split._agent_chunks(torch.Size((TINY.num_uavs, 8)))) == TINY.num_uavs
    rows = [_rows(tr, 3) for tr in (whole, split)]
    for a, b in zip(*rows, strict=True):
        assert (a["q_loss"] is None is b["q_loss"]
                or b["q_loss"] == pytest.approx(a["q_loss"], rel=1e-4))
    for (name, a), b in zip(whole.q.state_dict().items(), split.q.state_dict().values(),
                            strict=True):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-5, msg=name)


def test_q_at_the_taken_sensor_is_the_full_heads_entry_in_value_and_gradient():
    """A gradient step scores only the taken sensor (and double DQN's target only the online
    pick): the same Q and the same gradient as scoring every sensor and picking one."""
    torch.manual_seed(0)
    j = 9
    net = SensorQNet(j, encoder=8, hidden=16)
    obs = _obs(j, shape=(3, 6))
    sensor = torch.randint(0, j, (3, 6), generator=torch.Generator().manual_seed(2))
    full = net(obs).gather(-1, sensor[..., None]).squeeze(-1)
    full_grad = torch.autograd.grad(full.square().sum(), list(net.parameters()))
    picked = q_at(net, obs, sensor)
    assert picked.shape == (3, 6)
    torch.testing.assert_close(picked, full, rtol=1e-6, atol=1e-6)
    for a, b in zip(torch.autograd.grad(picked.square().sum(), list(net.parameters())),
                    full_grad, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    flat = AgentMLP(3, 4, (8,), j, out_gain=1.0)  # the flat ablation: every output, one picked
    x = torch.rand(3, 6, 4)
    torch.testing.assert_close(q_at(flat, x, sensor),
                               flat(x).gather(-1, sensor[..., None]).squeeze(-1))


def test_an_iteration_before_the_first_gradient_step_reports_no_loss(tmp_path):
    """Before ``learning_starts`` no step is taken: the row's q_loss is None, an empty cell
    in metrics.csv, not NaN."""
    from rl.training import write_metrics

    trainer = DQNTrainer(TINY, DQNConfig(hidden=16, num_envs=2, learning_starts=10**6), 5, 8)
    row = trainer.iterate()
    assert row["q_loss"] is None and row["grad_steps"] == 0
    write_metrics(tmp_path / "metrics.csv", [row])
    text = (tmp_path / "metrics.csv").read_text()
    assert "nan" not in text.lower() and ",," in text
