"""Learning guided by the equilibrium (rl/guide.py, ``ppo.guide``): the targets read from the
observation are the MFG controller's own action; the loss toward them vanishes at the MFG
policy; each option changes what it documents — the warm start the initial policy (toward
the MFG's, on the unguided run's episodes), the regulariser the loss (nothing at weight 0, an
annealed pull otherwise), the value shaping the rewards (telescoping to −k Φ(s_0), Φ = −u J /
scale) — and a solution solved for another scenario is refused in one line."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from shaping_checks import assert_shaping_telescopes

from mfg.runs.config import UserInputError
from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.distributions import ConditionalHybridDistribution
from rl.guide import anneal, load_guide
from rl.mfg_policy import MFGPolicy
from rl.mfhppo import PPOTrainer
from rl.observation import observe
from rl.sensor_obs import SENSOR_FEATURES, split_sensor_observation
from rl.train_config import PPOConfig, guide_parts

torch.set_num_threads(1)
SC = Scenario(num_uavs=3, num_sensors=8, area=500.0, seed=2)
NET = dict(encoder=8, hidden=16, lstm_hidden=16, num_envs=4, num_minibatches=2)


def _solve(scenario: Scenario, folder, polling: str = "proportional") -> str:
    from mfg.cli import main as solve_main

    sets = [f"--set={k}={getattr(scenario, k)}" for k in ("num_uavs", "num_sensors", "area",
                                                           "seed")]
    assert solve_main([*sets, "--set=solver.n=8", f"--set=solver.polling={polling}",
                       "--no-figures", "--out", str(folder)]) == 0
    return str(folder)


@pytest.fixture(scope="module")
def solution(tmp_path_factory):
    return _solve(SC, tmp_path_factory.mktemp("guide") / "mfg")


@pytest.fixture(scope="module")
def matching_solution(tmp_path_factory):
    return _solve(SC, tmp_path_factory.mktemp("guide_matching") / "mfg", polling="matching")


def _cfg(solution: str, **kw) -> PPOConfig:
    return PPOConfig(**NET, guide_solution=solution, **kw)


def _mfg_batch(guide, episodes: int = 4):
    """Observations (T, I, B, D) and the MFG's sensors of MFG-controller episodes (polling by
    the rule of the guide's model)."""
    core = SwarmCore(SC, episodes)
    core.reset(np.random.default_rng(99))
    mfg = MFGPolicy(guide.sol, polling="matching" if guide.polling == "matching" else "sample")
    mfg.reset(core, np.random.default_rng(98))
    obs, sensors = [], []
    for _ in range(SC.episode_slots):
        action = mfg.act(core)
        obs.append(observe(core, PPOConfig())[0])
        sensors.append(torch.from_numpy(action[2].T.copy()))
        core.step(*action)
    return torch.stack(obs), torch.stack(sensors)


def _distance(net, guide, obs, sensors) -> float:
    with torch.no_grad():
        dist, _, _ = net(obs, net.initial_state(obs.shape[2]))
        kl, l2 = guide.loss(dist, obs, sensors)
    return float((kl + l2).mean())


def test_targets_are_the_mfg_controllers_action(solution):
    """Read from the flat observation alone, the targets equal what MFGPolicy computes from
    the simulator's state: π_j ∝ A_j p_ij and v*(x, t)."""
    guide = load_guide(_cfg(solution, guide="kl"), SC)
    core = SwarmCore(SC, 5)
    core.reset(np.random.default_rng(1))
    policy = MFGPolicy(guide.sol)
    policy.reset(core, np.random.default_rng(2))
    for _ in range(7):  # a state inside the episode
        core.step(*policy.act(core))
    tg = guide.targets(observe(core, PPOConfig())[0])  # (I, B, ...)
    w = core.p_link(core.distances()) * core.state.aoi[:, None, :]
    np.testing.assert_allclose(tg.probs.numpy(), (w / w.sum(-1, keepdims=True)).transpose(1, 0, 2),
                               rtol=1e-5, atol=1e-7)
    heading, speed = policy.velocity(core)
    np.testing.assert_allclose(tg.heading_weight.numpy(), (speed / SC.v_max).T, atol=1e-5)
    moving = speed.T > 1e-3
    np.testing.assert_allclose(tg.heading.numpy()[moving], heading.T[moving], atol=1e-4)


def test_matching_targets_are_the_matching_controllers_action(matching_solution):
    """On a solver.polling = 'matching' solution the discrete target is the one-hot of the
    sensor MFGPolicy(polling="matching") polls (the finite swarm's assignment, read from the
    observation's assignment mark) and the continuous one its v*, at states inside episodes."""
    guide = load_guide(_cfg(matching_solution, guide="kl", speed="arrive"), SC)
    assert guide.polling == "matching"
    core = SwarmCore(SC, 5)
    core.reset(np.random.default_rng(3))
    policy = MFGPolicy(guide.sol, polling="matching")
    policy.reset(core, np.random.default_rng(4))
    for slot in range(12):
        tg = guide.targets(observe(core, PPOConfig())[0])  # (I, B, ...)
        heading, speed, sensor = policy.act(core)
        expected = np.zeros((SC.num_uavs, 5, SC.num_sensors))
        np.put_along_axis(expected, sensor.T[..., None], 1.0, axis=-1)
        np.testing.assert_array_equal(tg.probs.numpy(), expected, err_msg=f"slot {slot}")
        np.testing.assert_allclose(tg.heading_weight.numpy(), (speed / SC.v_max).T, atol=1e-5)
        moving = speed.T > 1e-3
        np.testing.assert_allclose(tg.heading.numpy()[moving], heading.T[moving], atol=1e-4)
        core.step(heading, speed, sensor)


def test_matching_warm_start_clones_the_matching_controller(matching_solution):
    """The warm start flies the matching controller and moves the initial policy toward it:
    the assignment's sensor becomes far likelier than under the untrained policy."""
    plain = PPOTrainer(SC, PPOConfig(**NET, speed="arrive"), 5)
    warm = PPOTrainer(SC, _cfg(matching_solution, guide="warm", speed="arrive",
                               guide_bc_steps=300), 5)
    obs, _ = _mfg_batch(warm.guide)
    sensors = warm.guide.targets(obs).probs.argmax(-1)  # the assignment's sensors
    before, after = _distance(plain.net, warm.guide, obs, sensors), _distance(
        warm.net, warm.guide, obs, sensors)
    assert after < 0.5 * before, (before, after)


def test_a_hidden_assignment_cannot_imitate_a_matching_solution(matching_solution, tmp_path,
                                                                 capsys):
    """ppo.assignment = none hides the assignment the matching controller polls by: the guide
    is refused in one line naming the solution's polling model and the learner's setting."""
    with pytest.raises(UserInputError, match="solver.polling = 'matching'.*ppo.assignment"):
        load_guide(_cfg(matching_solution, guide="warm", assignment="none"), SC)
    assert load_guide(_cfg(matching_solution, guide="warm", assignment="assigned+prices"),
                      SC).polling == "matching"
    with pytest.raises(UserInputError, match="speed = 'free' or 'arrive'"):
        _cfg(matching_solution, guide="warm", speed="myopic")
    from rl.cli import main

    argv = ["--algo", "mfhppo", "--train-episodes", "4", "--out", str(tmp_path / "run"),
            "--set", "num_uavs=3", "--set", "num_sensors=8", "--set", "area=500",
            "--set", "seed=2", "--set", "ppo.guide=warm", "--set", "ppo.assignment=none",
            "--set", f"ppo.guide_solution={matching_solution}"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "solver.polling = 'matching'" in err and "ppo.assignment = 'none'" in err


def test_guide_loss_vanishes_at_the_mfg_policy(solution):
    guide = load_guide(_cfg(solution, guide="kl"), SC)
    obs, sensors = _mfg_batch(guide, 2)
    tg = guide.targets(obs)
    rows, _ = split_sensor_observation(obs, SC.num_sensors)
    dx, dy = (SENSOR_FEATURES.index(f) for f in ("dx", "dy"))
    bearing = torch.atan2(rows[..., dy], rows[..., dx])  # of each sensor

    def mfg_mean(sensor):
        b = bearing.gather(-1, sensor[..., None]).squeeze(-1)
        return torch.stack([(tg.heading - b) / np.pi, tg.speed_u], -1)

    exact = ConditionalHybridDistribution(torch.log(tg.probs.clamp_min(1e-30)), mfg_mean,
                                          torch.zeros(2))
    kl, l2 = guide.loss(exact, obs, sensors)
    assert float(kl.abs().max()) < 1e-4 and float(l2.max()) < 1e-8
    net = PPOTrainer(SC, PPOConfig(**NET), 0).net
    assert _distance(net, guide, obs, sensors) > 0.1  # an untrained policy is far from it


def test_motion_weight_scales_the_l2_only(solution):
    """ppo.guide_motion_weight multiplies the continuous head's L2 toward v* and leaves the
    KL over the sensors as it is (0: the polling rule alone is imitated)."""
    obs, sensors = _mfg_batch(load_guide(_cfg(solution, guide="kl"), SC), 2)
    net = PPOTrainer(SC, PPOConfig(**NET), 0).net
    with torch.no_grad():
        dist, _, _ = net(obs, net.initial_state(obs.shape[2]))
        losses = {w: load_guide(_cfg(solution, guide="kl", guide_motion_weight=w), SC).loss(
            dist, obs, sensors) for w in (0.0, 1.0, 3.0)}
    assert float(losses[1.0][1].mean()) > 0.01 and float(losses[0.0][1].abs().max()) == 0.0
    torch.testing.assert_close(losses[3.0][1], 3.0 * losses[1.0][1])
    for w in (0.0, 3.0):
        torch.testing.assert_close(losses[w][0], losses[1.0][0])


def test_warm_start_moves_the_initial_policy_to_the_mfg_on_the_same_episodes(solution):
    plain = PPOTrainer(SC, PPOConfig(**NET), 5)
    warm = PPOTrainer(SC, _cfg(solution, guide="warm", guide_bc_steps=300), 5)
    obs, sensors = _mfg_batch(warm.guide)  # other episodes than the clone's
    before, after = _distance(plain.net, warm.guide, obs, sensors), _distance(
        warm.net, warm.guide, obs, sensors)
    assert after < 0.5 * before, (before, after)
    assert warm.guide_stats["bc_loss_last"] < warm.guide_stats["bc_loss_first"]
    # the cloning used its own streams: PPO then sees the unguided run's episodes
    assert warm.env_rng.bit_generator.state == plain.env_rng.bit_generator.state
    assert torch.equal(warm.gen.get_state(), plain.gen.get_state())


def test_regulariser_changes_the_loss_as_documented(solution):
    """Weight 0: the unguided run exactly; weight > 0: the policy is pulled toward the MFG's
    (closer than the unguided run after the same updates); the weight anneals linearly."""
    free = dict(target_kl=0.0, lr=1e-2)  # every step runs, and big enough to see in 4 rollouts
    plain = PPOTrainer(SC, PPOConfig(**NET, **free), 3)
    zero = PPOTrainer(SC, _cfg(solution, guide="kl", guide_coef=0.0, **free), 3)
    pulled = PPOTrainer(SC, _cfg(solution, guide="kl", guide_coef=5.0, guide_anneal=0, **free),
                        3)
    for _ in range(4):
        a, b, c = plain.iterate(), zero.iterate(), pulled.iterate()
        for key in ("avg_aoi", "pg_loss", "v_loss", "entropy"):
            assert a[key] == b[key], key
        assert c["guide_beta"] == 5.0
    obs, sensors = _mfg_batch(pulled.guide)
    assert _distance(pulled.net, pulled.guide, obs, sensors) < 0.9 * _distance(  # 0.81 measured
        plain.net, pulled.guide, obs, sensors)
    annealed = PPOTrainer(SC, _cfg(solution, guide="kl", guide_coef=2.0, guide_anneal=8), 3)
    betas = [annealed.iterate()["guide_beta"] for _ in range(3)]
    assert betas == [2.0, 1.0, 0.0]
    assert anneal(2.0, 0, 10**6) == 2.0


def test_value_shaping_telescopes_to_minus_the_start_potential(solution):
    """Φ_i = −u(x_i, t) J / scale (at a cell centre exactly the solution's u); the discounted
    sum of k (γ Φ(s') − Φ(s)) over an episode is −k Φ(s_0), whatever was done, and the
    rollout itself is the unguided one."""
    k, gamma = 0.5, 0.9
    plain = PPOTrainer(SC, PPOConfig(**NET, gamma=gamma), 4)
    shaped = PPOTrainer(SC, _cfg(solution, guide="value", guide_value_weight=k, gamma=gamma), 4)
    guide = shaped.guide
    start = SwarmCore(SC, NET["num_envs"])
    start.reset(np.random.default_rng(0))
    start.state.pos[:] = guide.sol.x[3]  # every UAV at the centre of cell (3, 3)
    np.testing.assert_allclose(guide.value_potential(start),
                               -guide.value[0, 3, 3] * SC.num_sensors / start.aoi_scale)
    first = PPOTrainer(SC, PPOConfig(**NET, gamma=gamma), 4)
    first.core.reset(first.env_rng)
    phi0 = guide.value_potential(first.core).T
    assert_shaping_telescopes(plain, shaped, phi0, k, gamma, SC.episode_slots)


def test_a_solution_of_another_scenario_is_refused(solution, tmp_path):
    other = _solve(dataclasses.replace(SC, num_uavs=4), tmp_path / "four")
    with pytest.raises(UserInputError, match="num_uavs"):
        load_guide(_cfg(other, guide="kl"), SC)
    with pytest.raises(UserInputError, match="sensors differ"):
        load_guide(_cfg(solution, guide="kl"), dataclasses.replace(SC, seed=9))
    with pytest.raises(UserInputError, match="does not exist"):
        load_guide(_cfg(str(tmp_path / "none"), guide="kl"), SC)
    with pytest.raises(UserInputError, match="needs guide_solution"):
        PPOConfig(guide="warm")
    with pytest.raises(UserInputError, match="is set but"):
        PPOConfig(guide="none", guide_solution=solution)
    # under the default guide = auto a solution is the search's equilibrium candidate
    assert PPOConfig(guide_solution=solution).guide == "auto"
    with pytest.raises(UserInputError, match="ppo.guide"):
        guide_parts("warm+shout")
    assert guide_parts("warm+kl+value") == {"warm", "kl", "value"}


def test_train_rl_refuses_a_mismatched_solution_in_one_line(solution, tmp_path, capsys):
    from rl.cli import main

    argv = ["--algo", "mfhppo", "--train-episodes", "4", "--out", str(tmp_path / "run"),
            "--set", "num_uavs=4", "--set", "num_sensors=8", "--set", "area=500",
            "--set", "seed=2", "--set", "ppo.guide=kl", "--set", f"ppo.guide_solution={solution}"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "num_uavs" in err
    assert not (tmp_path / "run").exists()
    assert list(tmp_path.iterdir()) == []  # not even the hidden training folder
