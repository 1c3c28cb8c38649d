"""The PettingZoo wrapper: PettingZoo's own API and seed tests, actions, infos, state."""

import math

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from rl.env import parallel_env

SMALL = {"num_uavs": 4, "num_sensors": 10, "episode_slots": 12}


def test_pettingzoo_parallel_api_test():
    parallel_api_test(parallel_env(**SMALL), num_cycles=30)


def test_pettingzoo_parallel_seed_test():
    parallel_seed_test(lambda: parallel_env(**SMALL))


def _actions(env, heading=0.0, speed=5.0, sensor=0):
    return {a: {"move": np.array([heading, speed], dtype=np.float32), "sensor": sensor}
            for a in env.agents}


def test_episode_runs_to_truncation_with_aoi_and_cost_in_infos():
    env = parallel_env(**SMALL)
    obs, infos = env.reset(seed=3)
    assert set(obs) == set(env.possible_agents)
    for t in range(SMALL["episode_slots"]):
        obs, rew, term, trunc, infos = env.step(_actions(env, sensor=t % 10))
        info = infos["uav_0"]
        assert info["cost"] == pytest.approx(info["aoi"].mean())
        assert all(r == -info["cost"] for r in rew.values())
        assert not any(term.values())
    assert all(trunc.values()) and env.agents == []
    assert env.state().shape == env.state_space.shape


def test_out_of_range_actions_are_clipped_and_counted():
    env = parallel_env(**SMALL)
    env.reset(seed=0)
    acts = _actions(env)
    acts["uav_1"] = {"move": [0.0, 99.0], "sensor": 2}
    acts["uav_2"] = {"move": [3 * math.pi, 1.0], "sensor": 2}
    _, _, _, _, infos = env.step(acts)
    assert [infos[a]["clipped"] for a in env.agents] == [0, 1, 1, 0]
    assert infos["uav_0"]["clipped_total"] == 2


@pytest.mark.parametrize("bad, fragment", [
    ({"move": [0.0, 1.0]}, "must be {'move'"),
    ({"move": [0.0], "sensor": 1}, "2 finite numbers"),
    ({"move": [np.nan, 1.0], "sensor": 1}, "2 finite numbers"),
    ({"move": [0.0, 1.0], "sensor": 10}, "out of range [0, 9]"),
    ({"move": [0.0, 1.0], "sensor": 1.5}, "must be an integer"),
    ("fly", "must be {'move'"),
])
def test_malformed_actions_raise_clearly(bad, fragment):
    env = parallel_env(**SMALL)
    env.reset(seed=0)
    acts = _actions(env)
    acts["uav_3"] = bad
    with pytest.raises(ValueError) as err:
        env.step(acts)
    assert fragment in str(err.value) and "uav_3" in str(err.value)


def test_missing_agent_raises():
    env = parallel_env(**SMALL)
    env.reset(seed=0)
    acts = _actions(env)
    del acts["uav_0"]
    with pytest.raises(ValueError, match="missing"):
        env.step(acts)


def test_sensor_observation_and_difference_reward_options():
    """The learners' observation and reward through PettingZoo: its API test passes, the
    observation is the batched core's, rewards are per agent and add up to the ages removed."""
    from rl.sensor_obs import sensor_observation

    kw = dict(observation="sensor", reward="difference", **SMALL)
    parallel_api_test(parallel_env(**kw), num_cycles=12)
    env = parallel_env(**kw)
    obs, _ = env.reset(seed=1)
    np.testing.assert_array_equal(obs["uav_2"], sensor_observation(env.core)[0, 2])
    assert env.observation_space("uav_0").shape == obs["uav_0"].shape
    before = env.core.state.aoi.copy()
    obs, rewards, *_ = env.step({a: {"move": np.array([0.0, 0.0]), "sensor": k}
                                 for k, a in enumerate(env.agents)})  # distinct sensors
    removed = (before[0] + 1.0 - env.core.state.aoi[0]).sum() / env.core.aoi_scale
    assert sum(rewards.values()) == pytest.approx(removed)
    with pytest.raises(ValueError, match="observation"):
        parallel_env(observation="grid")
