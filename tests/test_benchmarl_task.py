"""Our task in BenchMARL (rl/benchmarl_task.py; the optional benchmarl extra, skipped without
it): the TorchRL env passes TorchRL's own spec check, BenchMARL builds MAPPO and IPPO
experiments on it, and the adapter that lets our evaluation score a BenchMARL actor feeds it
exactly the observations the env gives it."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("benchmarl", reason="the benchmarl extra: pip install -e '.[benchmarl]'")

import torch  # noqa: E402
from benchmarl.algorithms import IppoConfig, MappoConfig  # noqa: E402
from benchmarl.experiment import Experiment  # noqa: E402
from benchmarl.models.mlp import MlpConfig  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from mfg.system.scenario import Scenario  # noqa: E402
from rl.benchmarl_task import (  # noqa: E402
    GROUP,
    BenchMARLPolicy,
    build_experiment,
    experiment_config,
    load_benchmarl,
    train_benchmarl,
    uav_aoi_task,
)
from rl.discrete_task import FixedMotion  # noqa: E402
from rl.evaluate import evaluate  # noqa: E402
from rl.sensor_obs import sensor_observation  # noqa: E402

SMALL = {"num_uavs": 3, "num_sensors": 5, "episode_slots": 6}

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning")


def test_task_env_passes_torchrl_spec_check():
    task = uav_aoi_task(**SMALL)
    env = task.get_env_fun(1, False, 0, "cpu")()
    check_env_specs(env)
    assert task.group_map(env) == {GROUP: ["uav_0", "uav_1", "uav_2"]}
    assert task.max_steps(env) == 6
    # 13 J + 9 floats per UAV (rl/sensor_obs.py)
    assert task.observation_spec(env)[GROUP, "observation"].shape == (3, 13 * 5 + 9)
    assert not task.supports_continuous_actions() and task.supports_discrete_actions()


@pytest.mark.parametrize("algorithm", [MappoConfig, IppoConfig])
def test_actor_through_our_adapter_sees_what_the_env_gives(tmp_path, algorithm):
    torch.manual_seed(0)
    scenario = Scenario(**SMALL, seed=2)
    experiment = Experiment(task=uav_aoi_task(scenario),
                            algorithm_config=algorithm.get_from_yaml(),
                            model_config=MlpConfig.get_from_yaml(), seed=0,
                            config=experiment_config(10, 6, tmp_path))
    env = uav_aoi_task(scenario).get_env_fun(1, False, 0, "cpu")()
    td = env.reset()
    core = env._env.core  # the PettingZoo env's simulator, B = 1
    np.testing.assert_allclose(td[GROUP, "observation"].numpy(), sensor_observation(core)[0],
                               rtol=1e-6)
    policy = BenchMARLPolicy(experiment.policy, "mappo")
    policy.reset(core, np.random.default_rng(0))
    logits = experiment.policy(td.clone())[GROUP, "logits"]
    _, speed, sensor = policy.act(core)
    np.testing.assert_array_equal(sensor[0], logits.argmax(-1).numpy())
    assert np.all(speed == 0.0)
    res = evaluate(FixedMotion(policy), scenario, 3, 0)
    assert np.all(np.isfinite(res.avg_aoi)) and res.avg_aoi.shape == (3,)


def test_saved_actor_loads_back(tmp_path):
    scenario = Scenario(**SMALL, seed=1)
    trained = build_experiment("ippo", scenario, 10, 3, tmp_path / "a").policy
    with torch.no_grad():  # stand-in for training: weights that differ from a fresh build
        for p in trained.parameters():
            p.add_(torch.randn_like(p))
    torch.save(trained.state_dict(), tmp_path / "w.pt")
    back = load_benchmarl("ippo", scenario, 3, tmp_path / "w.pt", tmp_path / "b")
    td = uav_aoi_task(scenario).get_env_fun(1, False, 0, "cpu")().reset()
    np.testing.assert_allclose(back.actor(td.clone())[GROUP, "logits"].detach(),
                               trained(td.clone())[GROUP, "logits"].detach())


@pytest.mark.slow
def test_one_default_batch_trains_and_is_scored_by_our_evaluation(tmp_path):
    """One collected batch of BenchMARL's defaults (6000 frames; minutes on one core)."""
    scenario = Scenario(**SMALL, seed=0)
    policy, rows = train_benchmarl("mappo", scenario, 10, 0, tmp_path)
    assert rows and rows[0]["episode"] == 6000 // 6
    assert (tmp_path / "benchmarl_policy.pt").is_file()
    res = evaluate(FixedMotion(policy), scenario, 4, 0)
    assert np.all(np.isfinite(res.avg_aoi))
