"""``ppo.reward = lasting``: the one-slot difference reward times the (discounted) number of
slots its removal lasts is the exact counterfactual of the episode's team cost, checked
against the simulator's own ages replayed without the delivery."""

import numpy as np
import pytest
import torch

from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.mfhppo import PPOTrainer
from rl.sensor_obs import delivery_counts, difference_reward, lasting_reward
from rl.train_config import PPOConfig

torch.set_num_threads(1)
SC = Scenario(num_uavs=5, num_sensors=4, area=300.0, episode_slots=12, seed=4,
              sampling_rate=0.3)


def _episode(scenario=SC, batch=3, seed=1):
    """A random episode: per slot the credit, sensors, deliveries, the sample ages before the
    slot and the ages after it."""
    core = SwarmCore(scenario, batch)
    rng = np.random.default_rng(seed)
    core.reset(rng)
    steps, n = scenario.episode_slots, scenario.num_uavs
    credit = np.empty((steps, n, batch))
    sensors = np.empty((steps, n, batch), dtype=np.int64)
    delivered = np.empty((steps, batch, scenario.num_sensors), dtype=bool)
    sample_before, aoi_after = [], []
    aoi0 = core.state.aoi.copy()
    for t in range(steps):
        sensor = rng.integers(0, scenario.num_sensors, (batch, n))  # some double deliveries
        removable = core.residual_age()
        sample_before.append(core.state.sample_age.copy())
        res = core.step(np.zeros((batch, n)), np.zeros((batch, n)), sensor)
        credit[t] = difference_reward(removable, sensor, res.success, core.aoi_scale).T
        sensors[t] = sensor.T
        delivered[t] = delivery_counts(sensor, res.success, scenario.num_sensors) > 0
        aoi_after.append(core.state.aoi.copy())
    return core, credit, sensors, delivered, aoi0, np.stack(sample_before), np.stack(aoi_after)


def _replayed_credit(t, b, j, delivered, aoi0, sample_before, aoi_after, gamma, scale):
    """The discounted sum over the slots from t of how much higher A_j is after each slot
    when sensor j is not delivered at slot t, replayed from the recorded ages."""
    before = aoi0[b, j] if t == 0 else aoi_after[t - 1, b, j]
    age = before + SC.slot  # slot t without the delivery
    total = 0.0
    for s in range(t, SC.episode_slots):
        if s > t and delivered[s, b, j]:  # both ages restart at the sample's
            age = sample_before[s, b, j] + SC.slot
        total += gamma ** (s - t) * (age - aoi_after[s, b, j])
        age += SC.slot
    return total / scale


@pytest.mark.parametrize("gamma", [1.0, 0.9])
def test_lasting_reward_is_the_episode_counterfactual(gamma):
    core, credit, sensors, delivered, aoi0, sample_before, aoi_after = _episode()
    lasting = lasting_reward(credit, sensors, delivered, gamma)
    checked = 0
    for t, i, b in zip(*np.nonzero(credit), strict=True):
        j = sensors[t, i, b]
        expected = _replayed_credit(t, b, j, delivered, aoi0, sample_before, aoi_after, gamma,
                                    core.aoi_scale)
        assert lasting[t, i, b] == pytest.approx(expected, rel=1e-9, abs=1e-12)
        checked += 1
    assert checked > 10
    assert (lasting[credit == 0] == 0).all()  # no delivery, or a shared one: no credit
    assert (lasting >= credit - 1e-12).all()  # a removal lasts at least its own slot


def test_one_slot_credit_sums_to_the_ages_at_the_horizon():
    """Why the lasting form: undiscounted, one UAV's one-slot credits add up to the drop of the
    ages from start to horizon plus their growth, whatever the ages were in between."""
    sc = Scenario(num_uavs=1, num_sensors=4, area=300.0, episode_slots=12, seed=4,
                  sampling_rate=0.3)
    core, credit, _, _, aoi0, _, aoi_after = _episode(sc)
    growth = sc.episode_slots * sc.slot * sc.num_sensors
    expected = (aoi0.sum(axis=1) + growth - aoi_after[-1].sum(axis=1)) / core.aoi_scale
    np.testing.assert_allclose(credit.sum(axis=(0, 1)), expected, rtol=1e-9)


def test_trainer_rollout_credits_the_lasting_reward():
    """The trainer's lasting rollout is its difference rollout (the same actions: rewards do
    not change what is sampled) credited by lasting_reward."""
    sc = Scenario(num_uavs=1, num_sensors=4, area=300.0, episode_slots=10, seed=3)
    rolls = {}
    for reward in ("difference", "lasting"):
        cfg = PPOConfig(num_envs=4, guide="none", gamma=1.0, reward=reward)
        rolls[reward] = PPOTrainer(sc, cfg, 0).collect()[0]
    diff, last = rolls["difference"], rolls["lasting"]
    torch.testing.assert_close(diff.sensor, last.sensor)
    sensors = diff.sensor.numpy().astype(np.int64)
    delivered = np.zeros((sc.episode_slots, 4, sc.num_sensors), dtype=bool)
    for t, i, b in zip(*np.nonzero(diff.reward.numpy() > 0), strict=True):
        delivered[t, b, sensors[t, i, b]] = True  # one UAV: every delivery is credited
    expected = lasting_reward(diff.reward.numpy().astype(np.float64), sensors, delivered, 1.0)
    np.testing.assert_allclose(last.reward.numpy(), expected, rtol=1e-6)
    assert (last.reward > diff.reward).any()
