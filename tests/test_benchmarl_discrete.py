"""The discrete variant of the task (rl/discrete_task.py), which BenchMARL trains on: the
PettingZoo env with ``action="sensor"`` passes PettingZoo's own API test, is the batched
simulator with the hovering rule slot for slot, and our learner trains on that simulator."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.discrete_task import FixedMotion, FixedMotionCore, discrete_trainer
from rl.env import parallel_env
from rl.evaluate import episode_rngs, evaluate, run_episodes
from rl.methods import make_heuristic
from rl.train_run import resolve_configs

SMALL = {"num_uavs": 3, "num_sensors": 5, "episode_slots": 6}


def test_discrete_env_passes_the_pettingzoo_api_test():
    env = parallel_env(observation="sensor", reward="difference", action="sensor", **SMALL)
    assert env.action_space("uav_0").n == 5
    parallel_api_test(env, num_cycles=10)


@pytest.mark.parametrize("action", ["hybrid", "sensor"])
def test_sensor_observations_lie_in_the_declared_space(action):
    """dist / L reaches sqrt(2): the space says so (it said [-1, 1] before, which TorchRL's spec
    check caught: a UAV 1.09 L from a sensor)."""
    env = parallel_env(observation="sensor", action=action, num_uavs=3, num_sensors=5,
                       episode_slots=3, seed=0)
    space = env.observation_space("uav_0")
    move = {"move": [0.0, 0.0], "sensor": 0} if action == "hybrid" else 0
    largest = 0.0
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        while obs:
            assert all(space.contains(o) for o in obs.values())
            largest = max(largest, max(float(o.max()) for o in obs.values()))
            if not env.agents:
                break
            obs, *_ = env.step({a: move for a in env.agents})
    assert largest > 1.0  # the case that mattered


def test_discrete_env_is_the_core_with_the_hovering_rule():
    """Same seed, same sensor choices: the env's costs and rewards are FixedMotionCore's."""
    sc = Scenario(**SMALL, seed=3)
    env = parallel_env(sc, observation="sensor", reward="team", action="sensor")
    env.reset(seed=11)
    core = FixedMotionCore(sc, 1, motion="hover")
    core.reset(np.random.default_rng(11))
    rng = np.random.default_rng(0)
    while env.agents:
        choice = rng.integers(0, sc.num_sensors, size=sc.num_uavs)
        _, rewards, _, _, _ = env.step({f"uav_{i}": int(k) for i, k in enumerate(choice)})
        # a commanded flight at full speed is ignored by the variant's simulator
        res = core.step(np.ones((1, 3)), np.full((1, 3), sc.v_max), choice[None])
        assert rewards["uav_0"] == pytest.approx(-float(res.cost[0]))
        np.testing.assert_allclose(env.core.state.pos, core.state.pos)
    assert np.all(core.state.speed == 0.0)


def test_discrete_env_refuses_bad_actions():
    env = parallel_env(action="sensor", **SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="out of range"):
        env.step({f"uav_{i}": 9 for i in range(3)})
    with pytest.raises(ValueError, match="action ="):
        parallel_env(action="continuous", **SMALL)
    with pytest.raises(ValueError, match="motion ="):
        parallel_env(action="sensor", motion="orbit", **SMALL)


def test_fixed_motion_policy_equals_running_in_the_fixed_motion_core():
    sc = Scenario(**SMALL, seed=1)
    namas = make_heuristic("namas")  # a heuristic that flies
    wrapped = evaluate(FixedMotion(namas), sc, 4, 5, batch_size=4).costs
    env_rng, policy_rng = episode_rngs(5)
    inside, _ = run_episodes(namas, FixedMotionCore(sc, 4), env_rng, policy_rng)
    np.testing.assert_allclose(wrapped, inside)
    flying = evaluate(namas, sc, 4, 5, batch_size=4).costs
    assert not np.allclose(flying, wrapped)  # hovering changes what NAMAS scores
    assert isinstance(FixedMotionCore(sc, 2), SwarmCore)


def test_our_learner_trains_on_the_discrete_variant():
    overrides = [f"{k}={v}" for k, v in SMALL.items()] + [
        "seed=0", "ppo.num_envs=2", "ppo.seq_len=6", "ppo.num_minibatches=2"]
    sc, cfg = resolve_configs("mfhppo", "default", None, overrides)
    trainer = discrete_trainer("mfhppo", sc, cfg, 4)
    assert isinstance(trainer.core, FixedMotionCore)
    row = trainer.iterate()
    assert row["episode"] == 2
    assert np.all(trainer.core.state.speed == 0.0)  # every slot it trained on hovered
