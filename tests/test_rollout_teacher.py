"""The rollout-improved teacher (rl/rollout_teacher.py): its decisions read the state and its
own sampled futures only, never the episode's draws; it improves a poor base controller on a
tiny scenario (paired CI)."""

import copy

import numpy as np
import pytest

from mfg.runs.config import UserInputError, from_mapping
from mfg.runs.intervals import mean_ci95
from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.evaluate import evaluate
from rl.heuristics import Matching
from rl.rollout_teacher import ExpectedCore, RolloutSettings, RolloutTeacher, SharedFuture

# Two fast UAVs from a corner depot of a 1200 m field: most sensors out of reach from it.
FAR = {"num_uavs": 2, "num_sensors": 6, "episode_slots": 12, "area": 1200.0, "v_max": 60.0,
       "uav_start": "depot", "depot_x": 0.05, "depot_y": 0.05, "depot_std": 150.0, "seed": 0}


def slow_base():
    return Matching(speed_frac=0.05)  # crawls toward its sensor: flying faster pays


def test_the_decision_never_reads_the_episodes_draws():
    sc = from_mapping(Scenario, FAR)
    core = SwarmCore(sc, 3)
    core.reset(np.random.default_rng(1))
    for _ in range(2):
        core.step(*slow_base().act(core))
    other = copy.deepcopy(core)
    other.rng = np.random.default_rng(99)  # a different future for the same state
    before = copy.deepcopy(core.rng.bit_generator.state)
    acts = []
    for c in (core, other):
        teacher = RolloutTeacher(slow_base, RolloutSettings(slots=12, samples=3), seed=5)
        teacher.reset(c, np.random.default_rng(0))
        acts.append(teacher.act(c))
    for a, b in zip(*acts, strict=True):
        np.testing.assert_array_equal(a, b)
    assert core.rng.bit_generator.state == before  # the episode's stream was not drawn
    assert acts[0][1].shape == (3, 2)


def test_shared_future_gives_every_candidate_the_same_draws():
    future = SharedFuture(np.random.default_rng(0), episodes=2, candidates=3, samples=4)
    draws = future.standard_normal((24, 5, 2)).reshape(2, 3, 4, 5, 2)
    np.testing.assert_array_equal(draws[:, 0], draws[:, 2])
    assert not np.array_equal(draws[0, 0, 0], draws[0, 0, 1])  # samples differ
    assert not np.array_equal(draws[0, 0], draws[1, 0])  # episodes differ


def test_rollouts_improve_a_slow_base_on_common_episodes():
    sc = from_mapping(Scenario, FAR)
    base = evaluate(slow_base(), sc, 32, 0)
    teacher = RolloutTeacher(slow_base, RolloutSettings(slots=12, samples=4,
                                                        speeds=(0.0, 1.0)), seed=0)
    better = evaluate(teacher, sc, 32, 0, batch_size=16)
    d, h = mean_ci95(better.avg_aoi - base.avg_aoi)
    assert d + h < 0  # below the base, paired 95% CI
    assert 0 < teacher.improved <= teacher.decided


def test_settings_are_checked():
    with pytest.raises(UserInputError, match="rollout samples"):
        RolloutSettings(samples=1)
    with pytest.raises(UserInputError, match="rollout speeds"):
        RolloutSettings(speeds=(1.5,))


def test_expected_core_ages_as_the_simulators_mean():
    """One slot from the same state: the expected model's ages equal the mean of 20,000
    sampled slots (no position noise, so only the polls are random), two UAVs on one sensor
    included."""
    sc = from_mapping(Scenario, {**FAR, "sigma": 0.0})
    copies = 20_000
    sampled, expected = SwarmCore(sc, copies), ExpectedCore(sc, 1)
    sampled.reset(np.random.default_rng(3))
    expected.reset(np.random.default_rng(3))
    expected.state.pos[:] = sampled.state.pos[:1] = [[100.0, 80.0], [60.0, 140.0]]
    sampled.state.pos[:] = sampled.state.pos[:1]
    sampled.state.aoi[:] = expected.state.aoi[0]
    heading, speed = np.full((1, 2), 0.5), np.array([[0.0, 20.0]])
    sensor = np.array([[0, 0]])
    expected.step(heading, speed, sensor)
    sampled.step(*(np.repeat(a, copies, 0) for a in (heading, speed, sensor)))
    mean = sampled.state.aoi.mean(0)
    se = sampled.state.aoi.std(0) / np.sqrt(copies)
    assert np.all(np.abs(mean - expected.state.aoi[0]) <= 4 * se + 1e-9)
    assert expected.state.aoi[0, 0] < expected.state.aoi[0, 1:].max()  # sensor 0 was polled


def test_a_committed_deviation_is_held_and_decided_every_commit_slots():
    sc = from_mapping(Scenario, FAR)
    teacher = RolloutTeacher(slow_base, RolloutSettings(slots=12, samples=2, commit=4,
                                                        speeds=(1.0,)), seed=0)
    core = SwarmCore(sc, 2)
    core.reset(np.random.default_rng(4))
    teacher.reset(core, np.random.default_rng(0))
    held = []
    for _ in range(12):
        heading, speed, sensor = teacher.act(core)
        held.append(teacher.override.copy())
        core.step(heading, speed, sensor)
    assert teacher.decided == 3 * 2 * 2  # slots 0, 4, 8; two episodes of two UAVs
    for start in (0, 4, 8):
        for slot in range(start + 1, start + 4):
            np.testing.assert_array_equal(held[slot], held[start])
