"""The designs that let PPO's gradient reach what the teacher does not do (issue 34): the
residual speed on the flight teacher (``ppo.speed = teacher``), the filters of the guide's KL
(``ppo.guide_filter``) and the lookahead controller as a teacher (``guide_teacher =
mfg-lookahead``, rl.guide.LookaheadGuide)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mfg.runs.config import UserInputError
from mfg.system.scenario import Scenario
from rl.actions import env_action
from rl.auto_guide import solve_teacher
from rl.core import SwarmCore
from rl.guide import FlightRule, LookaheadGuide, load_guide
from rl.indices import DEFAULT_WEIGHT
from rl.mfhppo import PPOTrainer
from rl.teacher_motion import teacher_motion
from rl.train_config import PPOConfig

torch.set_num_threads(1)
SC = Scenario(num_uavs=3, num_sensors=8, area=900.0, seed=2, episode_slots=12)
NET = dict(encoder=8, hidden=16, lstm_hidden=16, num_envs=4, num_minibatches=2,
           guide_bc_episodes=2, guide_bc_steps=4, heading_log_std=-1.5)
FLIGHT = dict(guide="warm+kl", guide_teacher="flight", guide_flight_speed=0.2,
              guide_flight_far_speed=0.6, guide_flight_far_distance=300.0)


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    """The matching equilibrium of SC (the teacher's 40-iteration solve), shared."""
    folder = tmp_path_factory.mktemp("teacher") / "sol"
    solve_teacher(SC, folder)
    return str(folder)


def _states(controller, episodes=4, seed=3):
    core = SwarmCore(SC, episodes)
    core.reset(np.random.default_rng(seed))
    controller.reset(core, np.random.default_rng(seed + 1))
    for _ in range(SC.episode_slots):
        action = controller.act(core)
        yield core, action
        core.step(*action)


def test_the_residual_speed_at_zero_flies_the_teacher():
    """speed = teacher with u_s = 0 (and the relative heading 0) is the rule's own flight."""
    rule = FlightRule(0.2, 0.6, 300.0)
    for core, (heading, speed, sensor) in _states(rule.controller()):
        zero = torch.zeros(SC.num_uavs, core.batch_size, 2)
        h, s, _ = env_action(core, zero, torch.from_numpy(sensor.T.copy()), "relative",
                             "teacher", rule)
        np.testing.assert_allclose(s, speed, atol=1e-9)
        moving = speed > 1e-9
        np.testing.assert_allclose(np.cos(h - heading)[moving], 1.0, atol=1e-9)
    # and its target is u_s = 0 wherever the reference sensor is
    guide = load_guide(PPOConfig(**NET, **FLIGHT, speed="teacher", speed_bias=0.0), SC)
    obs = torch.randn(2, SC.num_uavs, 1, 13 * SC.num_sensors + 9).abs()
    assert float(guide.targets(obs).speed_u.abs().max()) == 0.0


def _zero_residual_flies_the_teacher(cfg, guide):
    """Along the guide's own episodes, the residual's zero output flies the teacher's speed and
    heading exactly; yields each state and the teacher's speed there."""
    for core, (heading, speed, sensor) in _states(guide.controller()):
        zero = torch.zeros(SC.num_uavs, core.batch_size, 2)
        h, s, _ = env_action(core, zero, torch.from_numpy(sensor.T.copy()), "teacher",
                             "teacher", None, teacher_motion(cfg, core, DEFAULT_WEIGHT))
        np.testing.assert_allclose(s, speed, atol=1e-9)
        moving = speed > 1e-9
        np.testing.assert_allclose(np.cos(h - heading)[moving], 1.0, atol=1e-9)
        yield core, speed


def test_the_residual_on_the_equilibrium_flies_it_at_zero(solved):
    """heading = speed = teacher with an equilibrium teacher: the zero output flies the
    teacher's own velocity, and a run trains."""
    cfg = PPOConfig(**NET, guide="warm+kl", guide_solution=solved, heading="teacher",
                    speed="teacher", speed_bias=0.0)
    guide = load_guide(cfg, SC)
    assert guide.residual_heading and guide.residual_speed
    for _ in _zero_residual_flies_the_teacher(cfg, guide):
        pass
    trainer = PPOTrainer(SC, cfg, 0)
    roll, cost = trainer.collect()
    assert np.isfinite(cost).all() and roll.u.shape[:2] == (SC.episode_slots, SC.num_uavs)


@pytest.mark.parametrize("horizon", [0, 3])
def test_the_residual_on_the_lookahead_flies_its_horizon_at_zero(solved, horizon):
    """guide_teacher = mfg-lookahead with guide_lookahead_horizon = h: the guide's controller
    is the lookahead of horizon h, and the residual's zero output flies exactly it (the two
    horizons fly apart somewhere, so the key is not ignored)."""
    from mfg.solution_file import load_solution
    from rl.mfg_motion import Lookahead
    from rl.mfg_policy import MFGPolicy, with_value

    cfg = PPOConfig(**NET, guide="warm+kl", guide_solution=solved, heading="teacher",
                    speed="teacher", speed_bias=0.0, guide_teacher="mfg-lookahead",
                    guide_lookahead_horizon=horizon)
    guide = load_guide(cfg, SC)
    assert guide.controller().lookahead.horizon == horizon
    sol = with_value(solved, load_solution(solved))
    other = MFGPolicy(sol, polling="matching", motion="lookahead",
                      lookahead=Lookahead(horizon=8))
    apart = False
    for core, speed in _zero_residual_flies_the_teacher(cfg, guide):
        other.reset(core, np.random.default_rng(0))
        apart |= not np.allclose(other.act(core)[1], speed)
    assert apart


def test_the_lookahead_teacher_scores_the_learners_weight(solved):
    """The lookahead guide's controller polls by the learner's assignment weight, as the
    residual's teacher motion and the feedback guide do."""
    cfg = PPOConfig(**NET, guide="warm+kl", guide_solution=solved,
                    guide_teacher="mfg-lookahead")
    for weight in ("linear", "whittle"):
        assert load_guide(cfg, SC, weight).controller().weight.name == weight


def test_the_search_offers_every_lookahead_horizon(solved):
    """The equilibrium's candidates of ppo.guide = auto: its feedback and its lookahead at
    every horizon of evaluate-mfg's --lookahead-horizon auto, each with the keys that fly it."""
    from rl.auto_guide import MFG_TEACHERS, mfg_candidates
    from rl.mfg_motion import HORIZON_CHOICES

    where, candidates = mfg_candidates(SC, PPOConfig(guide_solution=solved), None)
    assert set(candidates) == set(MFG_TEACHERS) and len(candidates) == 1 + len(HORIZON_CHOICES)
    for name, keys in MFG_TEACHERS.items():
        policy = candidates[name]
        if keys["guide_teacher"] == "mfg":
            assert policy.motion == "feedback"
        else:
            assert policy.motion == "lookahead"
            assert policy.lookahead.horizon == keys["guide_lookahead_horizon"]
    assert PPOConfig().guide_lookahead_horizon == MFG_TEACHERS["mfg lookahead"][
        "guide_lookahead_horizon"] == 8  # evaluate-mfg's default horizon


def test_the_toward_heading_turns_the_teacher_to_the_sensor(solved):
    """heading = toward: u_h = 0 flies the equilibrium teacher's heading, u_h = 1 the bearing
    of the chosen sensor, u_h = 0.5 half way between the two (the shorter way round)."""
    cfg = PPOConfig(**NET, guide="warm+kl", guide_solution=solved, heading="toward",
                    speed="teacher", speed_bias=0.0)
    guide = load_guide(cfg, SC)
    assert guide.residual_heading
    for core, (heading, speed, sensor) in _states(guide.controller()):
        teacher = teacher_motion(cfg, core, DEFAULT_WEIGHT)
        delta = core.sensors[sensor] - core.state.pos
        bearing = np.arctan2(delta[..., 1], delta[..., 0])
        off = np.angle(np.exp(1j * (bearing - teacher[0])))
        chosen = torch.from_numpy(sensor.T.copy())
        for turn in (0.0, 0.5, 1.0):
            u = torch.zeros(SC.num_uavs, core.batch_size, 2)
            u[..., 0] = turn
            h, s, _ = env_action(core, u, chosen, "toward", "teacher", None, teacher)
            np.testing.assert_allclose(np.cos(h - teacher[0] - turn * off), 1.0, atol=1e-9)
            np.testing.assert_allclose(s, speed, atol=1e-9)
        moving = speed > 1e-9
        np.testing.assert_allclose(np.cos(teacher[0] - heading)[moving], 1.0, atol=1e-9)
    with pytest.raises(UserInputError, match="heading = 'toward'"):
        PPOConfig(**NET, **FLIGHT, heading="toward").check()


def test_the_residual_heading_needs_an_equilibrium_guide():
    with pytest.raises(UserInputError, match="heading = 'teacher'"):
        PPOConfig(**NET, heading="teacher", guide="none").check()
    with pytest.raises(UserInputError, match="heading = 'teacher'"):
        PPOConfig(**NET, **FLIGHT, heading="teacher").check()


@pytest.mark.parametrize("filt", ["advantage", "episode"])
def test_a_filter_changes_the_loss_not_the_episodes(filt):
    """The filtered run draws the same training episodes (the teacher's twin episodes copy the
    stream, they do not advance it) and applies the KL to fewer samples."""
    plain = PPOTrainer(SC, PPOConfig(**NET, **FLIGHT, speed="arrive"), 0)
    filtered = PPOTrainer(SC, PPOConfig(**NET, **FLIGHT, speed="arrive", guide_filter=filt), 0)
    a, b = plain.collect()[1], filtered.collect()[1]
    np.testing.assert_array_equal(a, b)  # the same rollout (same streams, same weights)
    if filt == "episode":
        teacher = filtered.teacher_costs()
        np.testing.assert_array_equal(teacher, filtered.teacher_costs())  # a copy, not a draw
        roll, cost = filtered.collect()
        expected = (teacher < cost.mean(axis=0)).astype(np.float32)
        np.testing.assert_array_equal(roll.guide_weight[0, 0].numpy(), expected)


def test_the_lookahead_teacher_records_its_own_actions(solved):
    """The recorded targets, read back, are the lookahead controller's sensor, speed and
    heading at each state; the warm start fits them."""
    cfg = PPOConfig(**{**NET, "guide_bc_steps": 20}, guide="warm+kl",
                    guide_teacher="mfg-lookahead", guide_solution=solved, speed="arrive")
    guide = load_guide(cfg, SC)
    assert isinstance(guide, LookaheadGuide)
    for core, action in _states(guide.controller()):
        tg = guide.unpack(guide.action_targets(core, action))
        heading, speed, sensor = action
        np.testing.assert_array_equal(tg.probs.argmax(-1).numpy(), sensor.T)
        frac = np.clip(speed / SC.v_max, 0.01, 0.99).T
        np.testing.assert_allclose(torch.sigmoid(tg.speed_u).numpy(), frac, rtol=1e-5)
        np.testing.assert_allclose(tg.heading.numpy(), heading.T, atol=1e-5)
    trainer = PPOTrainer(SC, cfg, 0)
    assert trainer.guide_stats["bc_loss_last"] < trainer.guide_stats["bc_loss_first"]
    roll, _ = trainer.collect()
    assert roll.teacher.shape == (SC.episode_slots, SC.num_uavs, 4, SC.num_sensors + 3)


def test_a_finished_runs_teacher_is_found_after_the_rename(tmp_path):
    """train-rl solves the teacher in .NAME.training/teacher_mfg and renames the folder to
    NAME when done: the residual's policy, restored later, reads NAME/teacher_mfg."""
    from rl.teacher_motion import solution_folder

    (tmp_path / "run" / "teacher_mfg").mkdir(parents=True)
    recorded = tmp_path / ".run.training" / "teacher_mfg"
    assert solution_folder(str(recorded)) == tmp_path / "run" / "teacher_mfg"
    assert solution_folder(str(recorded / "solution.npz")) == tmp_path / "run" / "teacher_mfg"
    other = tmp_path / "elsewhere" / "teacher_mfg"
    assert solution_folder(str(other)) == other  # no such run: left as it is (then refused)


def test_the_residual_flies_on_after_its_teachers_folder_is_gone(solved, tmp_path):
    """A trainer's temporary solve is removed once the guide has loaded it: the residual's
    teacher is loaded with it, so the rollouts and the trained policy still fly."""
    import shutil

    from rl.evaluate import evaluate

    folder = tmp_path / "temporary"
    shutil.copytree(solved, folder)
    cfg = PPOConfig(**NET, guide="warm+kl", guide_solution=str(folder), heading="teacher",
                    speed="teacher", speed_bias=0.0)
    trainer = PPOTrainer(SC, cfg, 0)
    shutil.rmtree(folder)
    trainer.iterate()
    assert np.isfinite(evaluate(trainer.policy(), SC, 2, 0).mean)
