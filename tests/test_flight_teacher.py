"""The matching flight as the guide's teacher (``ppo.guide_teacher = flight | flight-auto``,
rl/guide.py FlightGuide): its targets read from the observation are the flight's own action,
the warm start clones it (the policy's mode flies it on states it was not fitted on),
``flight-auto`` picks the best fraction on its own episodes, and bad settings are one-line
errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import rl.guide
from mfg.runs.config import UserInputError
from mfg.system.scenario import Scenario
from rl.actions import env_action
from rl.core import SwarmCore
from rl.guide import TEACHER_RULES, FlightRule, best_flight_rule, load_guide
from rl.heuristics import Matching
from rl.mfhppo import PPOTrainer
from rl.observation import observe
from rl.train_config import PPOConfig

torch.set_num_threads(1)
# 12 slots: short episodes keep the cloning and the flights fast
SC = Scenario(num_uavs=3, num_sensors=8, area=500.0, seed=2, episode_slots=12)
NET = dict(encoder=8, hidden=16, lstm_hidden=16, num_envs=4, num_minibatches=2,
           heading_log_std=-1.5, guide_teacher="flight", guide_flight_speed=0.25)


def _flight_states(rule: FlightRule, episodes: int, seed: int):
    """The core at each slot of ``rule``'s matching-flight episodes, with the flight's action."""
    core = SwarmCore(SC, episodes)
    core.reset(np.random.default_rng(seed))
    flight = rule.controller()
    flight.reset(core, np.random.default_rng(seed + 1))
    for _ in range(SC.episode_slots):
        action = flight.act(core)
        yield core, action
        core.step(*action)


@pytest.mark.parametrize("speed, far", [("arrive", 0.0), ("free", 0.0), ("arrive", 60.0),
                                        ("free", 60.0)])
def test_targets_fly_the_matching_flight(speed, far):
    """Sensor target = the flight's (assigned) sensor; the raw target action given it, mapped
    by the environment, is the flight's heading and speed (toward the sensor, never past it;
    with a far distance, the two-speed flight's)."""
    guide = load_guide(PPOConfig(**NET, speed=speed, guide="kl", guide_flight_far_speed=0.6,
                                 guide_flight_far_distance=far), SC)
    rule = FlightRule(0.25, 0.6, far)
    for core, (heading, spd, sensor) in _flight_states(rule, 5, 7):
        obs = observe(core, PPOConfig())[0]  # (I, B, D)
        tg = guide.targets(obs)
        np.testing.assert_array_equal(tg.probs.argmax(-1).numpy(), sensor.T)
        assert float(tg.probs.sum(-1).min()) == 1.0
        ref = torch.from_numpy(sensor.T.copy())
        u = torch.stack([torch.zeros_like(tg.speed_u), tg.speed_u], -1)  # relative heading 0
        h, s, _ = env_action(core, u, ref, "relative", speed)
        moving = spd > 1e-6
        np.testing.assert_allclose(np.cos(h - heading)[moving], 1.0, atol=1e-6)
        np.testing.assert_allclose(s, spd, atol=1e-4 * SC.v_max)


def test_warm_start_clones_the_flight_on_held_out_states():
    """After the warm start the policy's mode polls the flight's sensor and flies its speed
    and heading on episodes the clone never saw."""
    cfg = PPOConfig(**NET, speed="arrive", guide="warm", guide_bc_steps=40, guide_bc_episodes=8,
                    lr=1e-2)
    net = PPOTrainer(SC, cfg, 5).net
    same = total = 0
    errors, angle_errors = [], []
    state = net.initial_state(6)
    with torch.no_grad():
        for core, (heading, spd, sensor) in _flight_states(FlightRule(0.25), 6, 123):
            dist, _, state = net(observe(core, cfg), state)
            u, mode = dist.mode()
            h, s, j = env_action(core, u[0], mode[0], "relative", "arrive")
            same += int((j == sensor).sum())
            total += sensor.size
            errors.append(np.abs(s - spd)[j == sensor])
            moving = (j == sensor) & (spd > 0.1 * SC.v_max)
            angle_errors.append(np.abs(np.angle(np.exp(1j * (h - heading))))[moving])
    assert same / total > 0.95, same / total
    errors = np.concatenate(errors)  # the flight's speed is 0.25 v_max
    assert errors.mean() < 0.02 * SC.v_max and errors.max() < 0.1 * SC.v_max, errors.max()
    assert np.concatenate(angle_errors).max() < 0.1  # rad: toward the sensor


def test_flight_auto_takes_the_best_rule_on_its_own_episodes(monkeypatch):
    """``flight-auto`` flies every candidate rule on the same episodes of its own stream and
    keeps the lowest average AoI; a one-speed rule is the plain matching flight."""
    rules = (*TEACHER_RULES[:6], FlightRule(0.05, 0.6, 60.0), FlightRule(0.0, 0.3, 100.0))
    best = best_flight_rule(SC, 3, 3, rules)
    rng_seq = np.random.SeedSequence([3, 22, 1])

    def score(rule: FlightRule) -> float:
        core = SwarmCore(SC, 3)
        core.reset(np.random.default_rng(rng_seq))
        flight = rule.controller()
        return sum(float(core.step(*flight.act(core)).cost.mean())
                   for _ in range(SC.episode_slots))

    assert score(best) == min(score(r) for r in rules)
    core = SwarmCore(SC, 2)
    core.reset(np.random.default_rng(0))
    np.testing.assert_array_equal(np.stack(FlightRule(0.3).controller().act(core)),
                                  np.stack(Matching(0.3).act(core)))
    monkeypatch.setattr(rl.guide, "AUTO_EPISODES", 1)
    guide = load_guide(PPOConfig(**{**NET, "guide_teacher": "flight-auto"}, guide="kl"), SC)
    assert guide.rule == best_flight_rule(SC, 1, SC.seed)


def test_bad_teacher_settings_are_one_line_errors(tmp_path, capsys):
    with pytest.raises(UserInputError, match="guide_teacher = 'flight' has no solution"):
        PPOConfig(**NET, guide="kl+value")
    with pytest.raises(UserInputError, match="ppo.assignment"):
        load_guide(PPOConfig(**NET, guide="kl", assignment="none"), SC)
    from rl.cli import main

    base = ["--algo", "mfhppo", "--train-episodes", "4", "--set", "num_uavs=3",
            "--set", "num_sensors=8", "--set", "area=500", "--set", "episode_slots=12",
            "--set", "ppo.guide=warm"]
    for key, value, words in (("guide_flight_speed", "1.5", ("guide_flight_speed", "1")),
                              ("guide_teacher", "oracle", ("guide_teacher", "flight-auto"))):
        out = tmp_path / key
        assert main([*base, "--out", str(out), "--set", "ppo.guide_teacher=flight",
                     "--set", f"ppo.{key}={value}"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and all(w in err for w in words), err
        assert not out.exists()
