"""The learner at large J: each UAV's observation on K candidates (rl/sensor_topk.py,
``ppo.candidates``)."""

from __future__ import annotations

import numpy as np
import pytest

from mfg.runs.config import UserInputError
from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.heuristics import matching_schedule
from rl.indices import make_weight
from rl.sensor_obs import (
    CONTEXT_FEATURES,
    SENSOR_FEATURES,
    sensor_observation,
    split_sensor_observation,
)
from rl.sensor_topk import candidates, topk_observation
from rl.train_config import PPOConfig

UNPRICED = [f for f in SENSOR_FEATURES if f not in ("price", "slack")]


def _core(i: int, j: int, area: float, batch: int = 2) -> SwarmCore:
    core = SwarmCore(Scenario(num_uavs=i, num_sensors=j, area=area), batch)
    core.reset(np.random.default_rng(0))
    return core


def _step(core: SwarmCore, rng: np.random.Generator) -> None:
    shape = (core.batch_size, core.num_uavs)
    core.step(rng.uniform(-3, 3, shape), rng.uniform(0, 15, shape),
              rng.integers(0, core.num_sensors, shape))


def test_observation_shapes_and_candidates():
    """(B, I, K F + C) rows, K distinct real sensors per UAV, the assignment's among them."""
    core = _core(12, 300, 4000.0)
    rng = np.random.default_rng(1)
    for _ in range(3):
        obs, cand = topk_observation(core, 8)
        assert obs.shape == (2, 12, 8 * len(SENSOR_FEATURES) + len(CONTEXT_FEATURES))
        assert obs.dtype == np.float32 and np.all(np.isfinite(obs))
        assert cand.shape == (2, 12, 8) and cand.min() >= 0 and cand.max() < 300
        assert all(len(set(row)) == 8 for row in cand.reshape(-1, 8))
        rows, _ = split_sensor_observation(obs, 8)
        assigned = rows[..., SENSOR_FEATURES.index("assigned")]
        assert np.all(assigned.sum(axis=-1) == 1)  # the assignment's sensor made the cut
        _step(core, rng)


def test_candidates_are_the_best_gains_in_reach():
    """The K rows are the K largest p (A - S) of the UAV (the assigned sensor aside)."""
    core = _core(5, 200, 2000.0)
    cand, assigned = candidates(core, 6)
    gain = core.p_link(core.distances()) * core.residual_age()[:, None, :]
    for b in range(2):
        for i in range(5):
            best = set(np.argsort(-gain[b, i])[:6])
            assert len(best - set(cand[b, i])) <= 1  # at most one seat went to the assigned
            assert assigned[b, i] in cand[b, i]


def test_every_candidate_row_equals_the_dense_row_when_k_is_j():
    """K = J on a field where every link passes the tolerance: each row is the dense
    observation's row of the same sensor (the dual prices aside, which top-K leaves out)."""
    core = _core(6, 15, 700.0)
    rng = np.random.default_rng(2)
    for _ in range(3):
        dense, _ = split_sensor_observation(  # the candidates' assignment weighs p (A - S)
            sensor_observation(core, weight=make_weight("linear")), 15)
        obs, cand = topk_observation(core, 15)
        rows, _ = split_sensor_observation(obs, 15)
        same = np.take_along_axis(dense, np.repeat(cand[..., None], dense.shape[-1], -1), 2)
        for f in UNPRICED:
            k = SENSOR_FEATURES.index(f)
            np.testing.assert_allclose(rows[..., k], same[..., k], atol=1e-7, err_msg=f)
        _step(core, rng)


def test_assigned_matches_the_dense_assignment_within_reach():
    """Where every link passes the tolerance the candidates' assignment is the Hungarian one."""
    core = _core(6, 15, 700.0)
    _, assigned = candidates(core, 4)
    link = core.p_link(core.distances())
    dense = matching_schedule(link * core.residual_age()[:, None, :], link)  # the linear weight
    assert np.array_equal(assigned, dense)


def test_learner_trains_on_candidates_and_acts_on_real_sensors():
    """One PPO iteration with ppo.candidates = 6; the policy's sensors are indices into J."""
    pytest.importorskip("torch")
    from rl.mfhppo import PPOTrainer

    sc = Scenario(num_uavs=4, num_sensors=40, area=1500.0, episode_slots=8)
    trainer = PPOTrainer(sc, PPOConfig(candidates=6, num_envs=2, num_minibatches=1), 0)
    assert trainer.net.num_sensors == 6
    trainer.iterate()
    core = SwarmCore(sc, 2)
    core.reset(np.random.default_rng(3))
    policy = trainer.policy()
    policy.reset(core, np.random.default_rng(4))
    heading, speed, sensor = policy.act(core)
    assert sensor.shape == (2, 4) and sensor.max() < 40
    cand = candidates(core, 6)[0]
    assert all(sensor[b, i] in cand[b, i] for b in range(2) for i in range(4))


@pytest.mark.parametrize("other", [{"announce_rounds": 2}, {"assignment": "assigned+prices"},
                                   {"arch": "flat", "shared": True}])
def test_candidates_refuse_what_they_cannot_feed(other):
    with pytest.raises(UserInputError, match="candidates = 8 needs"):
        PPOConfig(candidates=8, **other)
