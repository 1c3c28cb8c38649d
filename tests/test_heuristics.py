"""Heuristic policies and the common-random-numbers evaluation."""

import numpy as np
import pytest
from scipy import stats

from mfg.runs.config import UserInputError
from mfg.runs.intervals import mean_ci95
from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.evaluate import evaluate
from rl.heuristics import (
    NAMAS,
    Announce,
    Circular,
    HeuristicConfig,
    announce_schedule,
)
from rl.methods import HEURISTICS, make_heuristic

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
    dist = core.distances()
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


# ----- announce-and-revise --------------------------------------------------------------------
def _random_instance(b=40, n=8, j=12, seed=0):
    """Continuous random weights and links: no ties in p_ij or in w_j p_ij (almost surely)."""
    rng = np.random.default_rng(seed)
    return rng.uniform(0.1, 5.0, size=(b, j)), rng.uniform(0.0, 1.0, size=(b, n, j))


def _scores(w, p):
    """(B, I, J) linear scores p_ij w_j of (B, J) weights and (B, I, J) links."""
    return w[:, None, :] * p


def _claim_counts(claim, j):
    return np.stack([np.bincount(c, minlength=j) for c in claim])


def test_announce_round_zero_is_every_uavs_own_argmax():
    w, p = _random_instance()
    np.testing.assert_array_equal(announce_schedule(_scores(w, p), p, 0),
                                  (w[:, None, :] * p).argmax(-1))


@pytest.mark.parametrize("n, j", [(8, 12), (8, 8), (3, 40)])
def test_announce_with_enough_rounds_claims_no_sensor_twice(n, j):
    w, p = _random_instance(n=n, j=j, seed=n + j)
    # Peaked weights make most UAVs want the same few sensors: many conflicts in round 0.
    w[:, :2] *= 50.0
    assert (_claim_counts(announce_schedule(_scores(w, p), p, 0), j) > 1).any()
    claim = announce_schedule(_scores(w, p), p, n - 1)  # keepers never lose: I - 1 rounds
    assert _claim_counts(claim, j).max() == 1
    np.testing.assert_array_equal(announce_schedule(_scores(w, p), p, 64), claim)  # no change


def test_announce_conflict_goes_to_the_better_link_and_the_loser_repicks_among_free():
    w = np.array([[10.0, 2.0, 1.0, 3.0]])
    p = np.array([[[0.6, 0.9, 0.2, 0.1],  # UAV 0: best score at sensor 0 (6.0)
                   [0.8, 0.1, 0.9, 0.1],  # UAV 1: sensor 0 (8.0), better link there: keeps it
                   [0.1, 0.2, 0.1, 0.9]]])  # UAV 2: sensor 3 alone (2.7), keeps it
    np.testing.assert_array_equal(announce_schedule(_scores(w, p), p, 0), [[0, 0, 3]])
    # UAV 0 loses sensor 0; sensor 3 is held by UAV 2, so it takes sensor 1 (1.8 > 0.2)
    np.testing.assert_array_equal(announce_schedule(_scores(w, p), p, 1), [[1, 0, 3]])
    # equal links: the lowest index keeps the sensor
    p_tie = p.copy()
    p_tie[0, 1, 0] = 0.6
    np.testing.assert_array_equal(announce_schedule(_scores(w, p_tie), p_tie, 1)[0, :2], [0, 2])


def test_announce_repicks_may_collide_and_the_next_round_resolves_them():
    w = np.array([[10.0, 5.0, 1.0]])
    p = np.array([[[0.9, 0.5, 0.4],   # keeps sensor 0 (best link)
                   [0.8, 0.6, 0.3],   # loses 0, re-picks 1; keeps it in round 2 (0.6 > 0.5)
                   [0.7, 0.5, 0.9]]])  # loses 0, re-picks 1 (2.5 > 0.9), then loses it: 2
    np.testing.assert_array_equal(announce_schedule(_scores(w, p), p, 1), [[0, 1, 1]])
    np.testing.assert_array_equal(announce_schedule(_scores(w, p), p, 2), [[0, 1, 2]])


def test_announce_on_the_simulator_hovers_or_flies_without_overshoot():
    core = SwarmCore(SC, 4)
    core.reset(np.random.default_rng(3))
    heading, speed, sensor = Announce(rounds=SC.num_uavs - 1).act(core)
    np.testing.assert_array_equal(speed, 0.0)
    assert _claim_counts(sensor, SC.num_sensors).max() == 1
    dist = core.distances()
    w = core.state.aoi
    np.testing.assert_array_equal(Announce(rounds=0, weight="linear").act(core)[2],
                                  (w[:, None, :] * core.p_link(dist)).argmax(-1))
    heading, speed, sensor2 = Announce(rounds=SC.num_uavs - 1, speed_frac=0.3).act(core)
    np.testing.assert_array_equal(sensor2, sensor)  # motion does not change the claims
    to_sensor = dist[np.arange(4)[:, None], np.arange(SC.num_uavs), sensor]
    np.testing.assert_allclose(speed, np.minimum(0.3 * SC.v_max, to_sensor / SC.slot))
    delta = core.sensors[sensor] - core.state.pos
    np.testing.assert_allclose(np.cos(heading) * np.linalg.norm(delta, axis=-1), delta[..., 0],
                               atol=1e-9)


def test_announce_weights_subtract_the_sample_age_under_poisson_sampling():
    sc = Scenario(num_uavs=3, num_sensors=10, area=600.0, sampling_rate=0.2, episode_slots=5)
    core = SwarmCore(sc, 2)
    core.reset(np.random.default_rng(0))
    for _ in range(3):
        core.step(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3), dtype=np.int64))
    assert core.state.sample_age.max() > 0
    w = core.state.aoi - core.state.sample_age
    expected = (w[:, None, :] * core.p_link(core.distances())).argmax(-1)
    np.testing.assert_array_equal(Announce(rounds=0, weight="linear").act(core)[2], expected)


def test_more_announce_rounds_do_not_raise_the_evaluated_aoi():
    sc = Scenario(num_uavs=6, num_sensors=25, area=600.0, episode_slots=30)
    means = [evaluate(Announce(rounds=k), sc, 16, seed=1).mean for k in (0, 1, 2, 4)]
    assert means[0] > means[1] >= means[2] >= means[3], means
    assert means[1] < 0.9 * means[0]  # one round already removes most double polls


def test_announce_config_keys_and_ranges():
    pol = make_heuristic("announce", HeuristicConfig(announce_rounds=2, announce_speed_frac=0.3))
    assert (pol.rounds, pol.speed_frac) == (2, 0.3)
    assert (make_heuristic("announce").rounds, make_heuristic("announce").speed_frac) == (4, 0.0)
    for bad in ({"announce_rounds": -1}, {"announce_rounds": 65}, {"announce_speed_frac": 1.5}):
        with pytest.raises(UserInputError, match="announce_"):
            HeuristicConfig(**bad)


def test_train_rl_runs_announce_with_its_heuristics_keys(tmp_path, capsys):
    import json

    from rl.cli import main

    out = tmp_path / "announce"
    assert main(["--algo", "announce", "--out", str(out), "--set", "num_uavs=3",
                 "--set", "num_sensors=8", "--set", "episode_slots=10",
                 "--set", "heuristics.announce_rounds=2",
                 "--set", "heuristics.announce_speed_frac=0.2",
                 "--eval-episodes", "4", "--no-progress"]) == 0
    assert "announce_rounds = 2" in (out / "config.toml").read_text()
    summary = json.loads((out / "summary.json").read_text())
    sc = Scenario(num_uavs=3, num_sensors=8, episode_slots=10)
    ref = evaluate(Announce(2, 0.2), sc, 4, seed=sc.seed)
    assert summary["avg_aoi_mean"] == pytest.approx(ref.mean, rel=1e-12)
    assert "average AoI" in capsys.readouterr().out


# ----- the max-weight assignment and the relaxation floor (docs/model.md §4b) -------------
def _best_assignment_value(w, p):
    """Brute force: the largest sum_i p_i,s(i) w_s(i) over injective maps of UAVs to sensors."""
    import itertools

    n, j = p.shape
    return max(sum(p[i, s[i]] * w[s[i]] for i in range(n))
               for s in itertools.permutations(range(j), n))


def test_matching_schedule_is_the_max_weight_assignment():
    from rl.heuristics import matching_schedule

    rng = np.random.default_rng(3)
    w, p = rng.uniform(0, 40, size=(20, 6)), rng.uniform(0, 1, size=(20, 4, 6))
    sensor = matching_schedule(_scores(w, p), p)
    for e in range(20):
        assert len(set(sensor[e])) == 4  # every sensor polled by at most one UAV
        value = sum(p[e, i, sensor[e, i]] * w[e, sensor[e, i]] for i in range(4))
        assert value == pytest.approx(_best_assignment_value(w[e], p[e]), rel=1e-12)


def test_matching_with_more_uavs_than_sensors_uses_every_uav_on_what_is_left():
    from rl.heuristics import matching_schedule

    rng = np.random.default_rng(4)
    w, p = rng.uniform(1, 40, size=(10, 3)), rng.uniform(0.2, 0.9, size=(10, 7, 3))
    sensor = matching_schedule(_scores(w, p), p)
    assert sensor.shape == (10, 7) and sensor.min() >= 0 and sensor.max() < 3
    for e in range(10):
        assert len(set(sensor[e])) == 3  # the first round covers every sensor
    with pytest.raises(ValueError, match="finite"):
        matching_schedule(np.full((1, 7, 3), np.nan), p[:1])


def test_matching_beats_greedy_on_common_random_numbers():
    """The assignment removes more expected age per slot than sequential greedy, and it
    shows in the score: paired 95% CI of matching - greedy below zero."""
    sc = Scenario(num_uavs=10, num_sensors=50, episode_slots=30)
    m = evaluate(make_heuristic("matching"), sc, 40, seed=2)
    g = evaluate(make_heuristic("greedy"), sc, 40, seed=2)
    diff, half = mean_ci95(m.avg_aoi - g.avg_aoi)
    assert diff + half < 0.0, (diff, half)


def test_matching_flies_toward_its_assigned_sensor_at_its_speed():
    sc = Scenario(num_uavs=4, num_sensors=12, area=2000.0, episode_slots=5)
    core = SwarmCore(sc, 3)
    core.reset(np.random.default_rng(0))
    pol = make_heuristic("matching", HeuristicConfig(matching_speed_frac=0.3))
    heading, speed, sensor = pol.act(core)
    delta = core.sensors[sensor] - core.state.pos
    np.testing.assert_allclose(heading, np.arctan2(delta[..., 1], delta[..., 0]))
    dist = np.linalg.norm(delta, axis=-1)
    np.testing.assert_allclose(speed, np.minimum(0.3 * sc.v_max, dist / sc.slot))
    assert np.all(make_heuristic("matching").act(core)[1] == 0.0)  # hovers by default


def test_oldest_first_is_optimal_for_the_relaxation():
    """Brute force over every schedule of 2 refreshes among 4 sensors for 3 slots."""
    import itertools

    from rl.floor import oldest_first_costs

    aoi0 = np.array([[3.0, 17.0, 8.0, 30.0], [1.0, 2.0, 39.0, 5.0]])
    floor = oldest_first_costs(aoi0, 2, 3, 1.0).mean(axis=0)
    pairs = list(itertools.combinations(range(4), 2))
    for e in range(2):
        best = np.inf
        for plan in itertools.product(pairs, repeat=3):
            a, total = aoi0[e].copy(), 0.0
            for chosen in plan:
                a += 1.0
                a[list(chosen)] = 1.0
                total += a.mean()
            best = min(best, total / 3)
        assert floor[e] == pytest.approx(best, rel=1e-12)


def test_floor_lies_below_every_heuristic_on_the_same_episodes():
    from rl.floor import evaluation_initial_ages, relaxation_floor

    sc = Scenario(num_uavs=5, num_sensors=20, area=600.0, episode_slots=15)
    floor = relaxation_floor(sc, 9, seed=4, batch_size=4)
    seen = []
    evaluate(make_heuristic("rstd"), sc, 9, seed=4, batch_size=4,
             observer=lambda c: seen.append(c.state.aoi.copy()) if c.state.t == 0 else None)
    np.testing.assert_array_equal(np.concatenate(seen),
                                  evaluation_initial_ages(sc, 9, 4, batch_size=4))
    for name in HEURISTICS:
        res = evaluate(make_heuristic(name), sc, 9, seed=4, batch_size=4)
        assert np.all(floor.avg_aoi <= res.avg_aoi + 1e-12), name


def test_train_rl_runs_matching_and_reports_the_floor(tmp_path):
    import json

    from rl.cli import main
    from rl.floor import relaxation_floor

    out = tmp_path / "matching"
    assert main(["--algo", "matching", "--out", str(out), "--set", "num_uavs=3",
                 "--set", "num_sensors=8", "--set", "episode_slots=10",
                 "--set", "heuristics.matching_speed_frac=0.2",
                 "--eval-episodes", "4", "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    sc = Scenario(num_uavs=3, num_sensors=8, episode_slots=10)
    floor = relaxation_floor(sc, 4, seed=sc.seed).mean
    assert summary["floor_avg_aoi_mean"] == pytest.approx(floor, rel=1e-12)
    assert summary["ratio_to_floor"] == pytest.approx(summary["avg_aoi_mean"] / floor)
    assert summary["ratio_to_floor"] >= 1.0


@pytest.mark.parametrize("kw, words", [({"seed": -1}, "seed = -1 is out of range"),
                                       ({"seed": 2**64}, "allowed [0, 9223372036854775807]"),
                                       ({"seed": 0, "policy_seed": -3}, "policy_seed = -3")])
def test_evaluate_names_a_seed_out_of_range(kw, words):
    """The Python API refuses a seed outside the seed setting's range by name (numpy said
    'expected non-negative integer' for -1 and took 2**64)."""
    with pytest.raises(ValueError, match=words.replace("[", r"\[")):
        evaluate(make_heuristic("greedy"), Scenario(num_uavs=2, num_sensors=3), 2, **kw)
