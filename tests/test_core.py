"""Physics of the batched simulator (docs/model.md §3)."""

import math

import numpy as np
import pytest

from mfg.system.channel import success_probability
from mfg.system.scenario import Scenario
from rl.core import SwarmCore, reflect
from rl.heuristics import RSTD


def run_random(sc, batch, seed, slots=None):
    core = SwarmCore(sc, batch)
    core.reset(np.random.default_rng(seed))
    pol = RSTD()
    pol.reset(core, np.random.default_rng(seed + 1000))
    traj = [core.state.pos.copy()]
    for _ in range(slots or sc.episode_slots):
        core.step(*pol.act(core))
        traj.append(core.state.pos.copy())
    return core, np.stack(traj)


def test_reflect_folds_any_overshoot_into_the_area():
    x = np.array([-0.5, -10.0, 0.0, 3.0, 10.0, 10.5, 25.0, -25.0])
    np.testing.assert_allclose(reflect(x, 10.0), [0.5, 10.0, 0.0, 3.0, 10.0, 9.5, 5.0, 5.0])


def test_uavs_never_leave_the_area_and_reflect_at_walls():
    sc = Scenario(num_uavs=20, num_sensors=10, area=100.0, v_max=40.0, sigma=5.0,
                  episode_slots=200)
    _, traj = run_random(sc, 8, 0)
    assert np.all((traj >= 0) & (traj <= sc.area))
    # A UAV flying straight at a wall at full speed comes back inside by the overshoot.
    core = SwarmCore(Scenario(num_uavs=1, num_sensors=1, area=100.0, sigma=0.0), 1)
    core.reset(np.random.default_rng(0))
    core.state.pos[:] = [[[95.0, 50.0]]]
    core.step(np.zeros((1, 1)), np.full((1, 1), 15.0), np.zeros((1, 1), dtype=int))
    np.testing.assert_allclose(core.state.pos[0, 0], [90.0, 50.0])


def test_speed_never_exceeds_v_max_and_clipping_is_reported():
    sc = Scenario(num_uavs=5, num_sensors=3, sigma=0.0)
    core = SwarmCore(sc, 2)
    core.reset(np.random.default_rng(1))
    core.state.pos[:] = 500.0
    speed = np.array([[0.0, 7.0, 15.0, 30.0, -4.0]] * 2)
    res = core.step(np.full((2, 5), 0.3), speed, np.zeros((2, 5), dtype=int))
    moved = np.linalg.norm(core.state.pos - 500.0, axis=-1)
    np.testing.assert_allclose(moved, [[0.0, 7.0, 15.0, 15.0, 0.0]] * 2, atol=1e-12)
    np.testing.assert_array_equal(res.clipped, [[False, False, False, True, True]] * 2)
    _, traj = run_random(Scenario(num_uavs=10, num_sensors=5, sigma=0.0), 4, 2)
    step_len = np.linalg.norm(np.diff(traj, axis=0), axis=-1)
    assert step_len.max() <= sc.v_max * sc.slot + 1e-9


def test_aoi_grows_by_slot_and_resets_on_delivery_and_cost_is_mean_aoi():
    sc = Scenario(num_uavs=3, num_sensors=6, slot=0.5)
    core = SwarmCore(sc, 4)
    core.reset(np.random.default_rng(2))
    pol = RSTD()
    pol.reset(core, np.random.default_rng(3))
    for _ in range(sc.episode_slots):
        before = core.state.aoi.copy()
        heading, speed, sensor = pol.act(core)
        res = core.step(heading, speed, sensor)
        delivered = np.zeros_like(before, dtype=bool)
        for b in range(4):
            delivered[b, sensor[b][res.success[b]]] = True
        expected = np.where(delivered, sc.slot, before + sc.slot)
        np.testing.assert_allclose(core.state.aoi, expected)
        np.testing.assert_allclose(res.cost, expected.mean(axis=1))


def test_empirical_success_rate_matches_p_d_s_within_ci():
    """Many seeded polls at fixed distances and speeds: success rate within a 99.9% CI."""
    sc = Scenario(num_uavs=4, num_sensors=1, sigma=0.0)
    n_batch = 5000
    core = SwarmCore(sc, n_batch, sensors=np.array([[200.0, 500.0]]))
    core.reset(np.random.default_rng(7))
    offsets = np.array([0.0, 300.0, 500.0, 700.0])
    speeds = np.array([0.0, 15.0, 7.5, 0.0])
    wins = np.zeros(4)
    trials = 0
    for _ in range(4):
        # Place each UAV so that after moving it sits at its distance from the sensor.
        core.state.pos[:, :, 0] = 200.0 + offsets - speeds
        core.state.pos[:, :, 1] = 500.0
        res = core.step(np.zeros((n_batch, 4)), np.broadcast_to(speeds, (n_batch, 4)),
                        np.zeros((n_batch, 4), dtype=int))
        wins += res.success.sum(axis=0)
        trials += n_batch
    p = success_probability(offsets, speeds, sc)
    rate = wins / trials
    half = 3.3 * np.sqrt(p * (1 - p) / trials) + 1e-12
    assert np.all(np.abs(rate - p) <= half), (rate, p)


def test_same_seed_same_trajectory_different_seed_different():
    sc = Scenario(num_uavs=6, num_sensors=12)
    a_core, a = run_random(sc, 3, 11)
    b_core, b = run_random(sc, 3, 11)
    _, c = run_random(sc, 3, 12)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a_core.state.aoi, b_core.state.aoi)
    assert not np.array_equal(a, c)


def test_malformed_actions_raise():
    core = SwarmCore(Scenario(num_uavs=2, num_sensors=3), 1)
    with pytest.raises(RuntimeError, match="reset"):
        core.step(np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2), dtype=int))
    core.reset(np.random.default_rng(0))
    zeros, idx = np.zeros((1, 2)), np.zeros((1, 2), dtype=int)
    with pytest.raises(ValueError, match="shape"):
        core.step(np.zeros((1, 3)), zeros, idx)
    with pytest.raises(ValueError, match="out of range"):
        core.step(zeros, zeros, idx + 3)
    with pytest.raises(ValueError, match="integers"):
        core.step(zeros, zeros, zeros)
    with pytest.raises(ValueError, match="finite"):
        core.step(np.full((1, 2), math.nan), zeros, idx)


def test_observations_and_mean_field():
    sc = Scenario(num_uavs=3, num_sensors=4)
    core = SwarmCore(sc, 2)
    core.reset(np.random.default_rng(0))
    obs = core.observations()
    assert obs.shape == (2, 3, core.obs_dim) and obs.dtype == np.float32
    assert np.all(np.abs(obs) <= 1.0)
    np.testing.assert_allclose(core.mean_field(), 0.0)  # nobody acted yet
    heading = np.array([[0.0, math.pi / 2, math.pi]] * 2)
    speed = np.array([[15.0, 0.0, 7.5]] * 2)
    sensor = np.array([[0, 1, 1]] * 2)
    core.step(heading, speed, sensor)
    mf = core.mean_field()[0]
    # UAV 0 sees UAVs 1 (hovering, sensor 1) and 2 (west at half speed, sensor 1).
    np.testing.assert_allclose(mf[0], [-0.5, 0.0, 0.25, 0.0, 1.0, 0.0, 0.0], atol=1e-12)
    # UAV 1 sees UAV 0 (east, full speed, sensor 0) and UAV 2.
    np.testing.assert_allclose(mf[1], [0.0, 0.0, 0.75, 0.5, 0.5, 0.0, 0.0], atol=1e-12)
    assert np.all(np.abs(core.observations()) <= 1.0)
    assert core.global_state().shape == (2, 2 * 3 + 4 + 1)


def test_poisson_sampling_newest_sample_age_matches_its_expectation_and_bounds_the_aoi():
    """sampling_rate lambda: the newest sample's age averages (1 - e^{-lambda t}) / lambda
    (the PDE's mfg.aging.sample_ages), a delivery sets A = S + dt, and A >= S throughout."""
    from mfg.aging import sample_ages

    sc = Scenario(num_uavs=10, num_sensors=20, episode_slots=12, sampling_rate=0.4, seed=3)
    core = SwarmCore(sc, 400)
    core.reset(np.random.default_rng(0))
    pol = RSTD()
    pol.reset(core, np.random.default_rng(1))
    expected = sample_ages(sc.episode_slots, sc.slot, sc.sampling_rate)
    for k in range(sc.episode_slots):
        before = core.state.sample_age.copy()
        res = core.step(*pol.act(core))
        s = core.state.sample_age
        assert np.all(core.state.aoi >= s - 1e-12)
        # the sample mean over 8000 sensors is within 5 standard errors of its expectation
        assert abs(s.mean() - expected[k + 1]) < 5 * s.std() / math.sqrt(s.size) + 1e-12
        delivered = np.zeros(core.state.aoi.shape, dtype=bool)
        rows = np.broadcast_to(np.arange(400)[:, None], res.success.shape)
        delivered[rows[res.success], core.state.sensor[res.success]] = True
        np.testing.assert_allclose(core.state.aoi[delivered], before[delivered] + sc.slot)


def test_generate_at_will_draws_no_sampling_numbers():
    """sampling_rate = 0 keeps the random numbers (and so every result) of runs without it."""
    a, _ = run_random(Scenario(num_uavs=4, num_sensors=6, episode_slots=5), 3, seed=7)
    assert a.state.sample_age is None
    b, _ = run_random(Scenario(num_uavs=4, num_sensors=6, episode_slots=5, sampling_rate=0.0),
                      3, seed=7)
    np.testing.assert_array_equal(a.state.aoi, b.state.aoi)
    np.testing.assert_array_equal(a.rng.random(3), b.rng.random(3))
