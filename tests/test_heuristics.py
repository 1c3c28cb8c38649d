"""Heuristic policies and the common-random-numbers evaluation."""

import numpy as np
import pytest
from scipy import stats

from mfg.scenario import Scenario
from rl.core import SwarmCore
from rl.evaluate import evaluate, mean_ci95
from rl.heuristics import HEURISTICS, NAMAS, Circular, _distances, make_heuristic

SC = Scenario(num_uavs=6, num_sensors=25, area=600.0, episode_slots=20)


def test_ci_matches_scipy_interval():
    x = np.random.default_rng(0).normal(3.0, 2.0, size=17)
    m, h = mean_ci95(x)
    lo, hi = stats.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=stats.sem(x))
    assert m == pytest.approx(x.mean())
    assert (m - h, m + h) == pytest.approx((lo, hi))


@pytest.mark.parametrize("name", HEURISTICS)
def test_evaluation_is_reproducible_and_batching_independent_of_policy(name):
    a = evaluate(make_heuristic(name), SC, 12, seed=5, batch_size=5)
    b = evaluate(make_heuristic(name), SC, 12, seed=5, batch_size=5)
    np.testing.assert_array_equal(a.avg_aoi, b.avg_aoi)
    assert a.avg_aoi.shape == (12,) and a.costs.shape == (SC.episode_slots, 12)
    c = evaluate(make_heuristic(name), SC, 12, seed=6, batch_size=5)
    assert not np.array_equal(a.avg_aoi, c.avg_aoi)


class _PollFirstSensor(Circular):
    """Same motion as Circular, different schedule: a second policy for the CRN check."""

    def act(self, core):
        heading, speed, sensor = super().act(core)
        return heading, speed, np.zeros_like(sensor)


def test_common_random_numbers_across_policies():
    """With one seed, two policies that fly alike but poll differently see the very same
    positions every slot: the simulator's draws do not depend on the actions."""
    from rl.evaluate import episode_rngs, run_episodes

    trajectories = []
    for pol in (Circular(), _PollFirstSensor()):
        core = SwarmCore(SC, 4)
        env_rng, pol_rng = episode_rngs(9)
        seen = []
        orig_step = core.step

        def step(*a, _orig=orig_step, _seen=seen, _core=core):
            res = _orig(*a)
            _seen.append(_core.state.pos.copy())
            return res

        core.step = step
        costs, _ = run_episodes(pol, core, env_rng, pol_rng)
        trajectories.append((np.stack(seen), costs))
    np.testing.assert_array_equal(trajectories[0][0], trajectories[1][0])
    assert not np.array_equal(trajectories[0][1], trajectories[1][1])


def test_informed_heuristics_beat_random_with_confidence():
    sc = Scenario(num_uavs=10, num_sensors=50)
    r = {n: evaluate(make_heuristic(n), sc, 40, seed=0) for n in ("rstd", "greedy", "circular")}
    for n in ("greedy", "circular"):
        assert r[n].mean + r[n].ci95 < r["rstd"].mean - r["rstd"].ci95, n


def test_namas_polls_oldest_sensor_in_its_neighbourhood():
    core = SwarmCore(SC, 3)
    core.reset(np.random.default_rng(0))
    pol = NAMAS(radius=200.0)
    _, _, sensor = pol.act(core)
    dist = _distances(core)
    for b in range(3):
        for i in range(SC.num_uavs):
            near = np.flatnonzero(dist[b, i] <= 200.0)
            if near.size:
                assert sensor[b, i] == near[np.argmax(core.state.aoi[b, near])]
            else:
                assert sensor[b, i] == np.argmax(core.state.aoi[b])


def test_circular_motion_settles_on_its_circle():
    sc = Scenario(num_uavs=4, num_sensors=5, sigma=0.0, episode_slots=150)
    core = SwarmCore(sc, 2)
    core.reset(np.random.default_rng(0))
    pol = Circular(radius_frac=0.3, speed_frac=0.5)
    pol.reset(core, np.random.default_rng(0))
    radii = []
    for _ in range(sc.episode_slots):
        core.step(*pol.act(core))
        radii.append(np.linalg.norm(core.state.pos - pol.motion.centres[None], axis=-1))
    expected = 0.3 * sc.area / 2  # 2x2 grid of cells
    np.testing.assert_allclose(radii[-1], expected, rtol=0.02)


def test_unknown_heuristic():
    with pytest.raises(ValueError, match="unknown heuristic"):
        make_heuristic("teleport")
