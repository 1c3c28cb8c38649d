"""The assignment weights (rl/indices.py, docs/model.md "Assignment weights"): each against its
formula, the finite-horizon Whittle index against its DP, ``linear`` against the rule before the
weights, the setting's validation and the learners' feature scale."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from mfg.runs.config import UserInputError
from mfg.system.scenario import Scenario
from rl.core import SwarmCore
from rl.evaluate import evaluate
from rl.heuristics import HeuristicConfig, Matching
from rl.indices import (
    DEFAULT_WEIGHT,
    WEIGHT_NAMES,
    WEIGHTS,
    feature_unit,
    finite_whittle_index,
    last_slots_index,
    make_weight,
    whittle_index,
)
from rl.methods import make_heuristic
from rl.sensor_obs import (
    CONTEXT_FEATURES,
    SENSOR_FEATURES,
    sensor_observation,
    split_sensor_observation,
)

SC = Scenario(num_uavs=2, num_sensors=3, episode_slots=10, slot=2.0, poll_capacity=0.8)


def _hand_core(aoi, scenario=SC, t=0):
    """A core whose ages (seconds) are set by hand."""
    core = SwarmCore(scenario, len(aoi))
    core.reset(np.random.default_rng(0))
    core.state.aoi[:] = aoi
    core.state.t = t
    return core


AOI = np.array([[2.0, 6.0, 21.0]])  # h = 1, 3, 10.5 slots (dt = 2 s)
LINK = np.array([[[1.0, 0.5, 0.1], [0.25, 0.9, 0.6]]])


def test_each_weight_is_its_formula_on_hand_made_ages_and_links():
    core = _hand_core(AOI)
    h = AOI / SC.slot
    p = SC.poll_capacity * LINK  # the success probability the indices take
    expected = {
        "linear": LINK * AOI[:, None, :],
        "maxweight": LINK * h[:, None, :] * (h[:, None, :] + 2.0),
    }
    n = np.floor(h)[:, None, :]  # whole ages: the closed form; between them, linear
    lattice = p * n / 2 * (n + (2.0 - p) / p)
    above = p * (n + 1) / 2 * (n + 1 + (2.0 - p) / p)
    frac = h[:, None, :] - n
    k = SC.episode_slots  # slots left at t = 0: the cap k p h
    expected["whittle"] = np.minimum((1 - frac) * lattice + frac * above, k * p * h[:, None, :])
    for name, want in expected.items():
        np.testing.assert_allclose(make_weight(name).score(core, LINK), want, rtol=1e-12)
    # hand values: maxweight of sensor 2 from UAV 0 is 0.1 * 10.5 * 12.5
    assert make_weight("maxweight").score(core, LINK)[0, 0, 2] == pytest.approx(13.125)
    # whittle at p = 0.8, h = 1: (0.8 / 2)(1 + 1.2 / 0.8) = 1.0 (= h at h = 1, any p)
    assert make_weight("whittle").score(core, LINK)[0, 0, 0] == pytest.approx(1.0)


def test_the_horizon_whittle_is_k_p_h_near_the_end_and_the_infinite_index_before():
    for t in (0, 6, 9):  # k = 10, 4, 1 slots left
        core = _hand_core(AOI, t=t)
        k = SC.episode_slots - t
        h = (AOI / SC.slot)[:, None, :]
        p = SC.poll_capacity * LINK
        want = np.where(k <= h + 1, k * p * h, np.minimum(whittle_index(h, p), k * p * h))
        np.testing.assert_allclose(make_weight("whittle-horizon").score(core, LINK), want)
    assert make_weight("whittle-horizon").score(_hand_core(AOI, t=9), LINK)[0, 1, 1] == (
        pytest.approx(1 * 0.8 * 0.9 * 3.0))


def test_weights_use_the_residual_age_under_poisson_sampling():
    sc = Scenario(num_uavs=2, num_sensors=3, sampling_rate=0.5, episode_slots=10)
    core = _hand_core(AOI, sc)
    core.state.sample_age[:] = [[1.0, 2.0, 5.0]]
    resid = AOI - core.state.sample_age
    np.testing.assert_allclose(make_weight("linear").score(core, LINK), LINK * resid[:, None])
    np.testing.assert_allclose(make_weight("maxweight").score(core, LINK),
                               LINK * (resid * (resid + 2))[:, None])


@pytest.mark.parametrize("p, h", [(0.1, 10.0), (0.3, 5.0), (0.5, 2.0), (0.5, 10.0),
                                  (0.3, 3.5), (0.1, 0.5), (0.3, 1.5)])
def test_the_finite_horizon_index_tends_to_the_closed_form_over_a_long_horizon(p, h):
    """The single-sensor DP with a subsidy, 150 slots left: the infinite-horizon closed form
    (p h / 2)(h + (2 - p) / p) within 0.1% at whole ages, its linear interpolation between
    them (where the closed form itself is up to 8% off: 4.8125 against 4.85 at p = 0.3,
    h = 3.5)."""
    assert finite_whittle_index(h, p, 150) == pytest.approx(float(whittle_index(h, p)),
                                                            rel=1e-3)


@pytest.mark.parametrize("p", [0.05, 0.4, 0.9])
@pytest.mark.parametrize("h", [1.0, 4.0, 12.5])
def test_the_finite_horizon_index_is_k_p_h_in_the_last_slots(p, h):
    """While k <= h + 1 no later poll pays at the tie price: the DP's index is exactly k p h
    (at the last slot, k = 1, the linear weight p h). (p = 1 is degenerate: at h = 1, k = 2
    polling and waiting tie for every price in [1, 2].)"""
    for k in range(1, int(h) + 2):
        assert finite_whittle_index(h, p, k) == pytest.approx(
            float(last_slots_index(h, p, k)), rel=1e-8, abs=1e-9)


@pytest.mark.parametrize("p", [1e-3, 0.05, 0.4, 1.0])
def test_every_finite_horizon_index_is_at_most_k_p_h_so_the_capped_whittle_vanishes_with_p(p):
    """The cap of the Whittle weights: the finite-horizon DP's index never exceeds k p h, and
    with it both Whittle weights tend to 0 with the link (the closed form alone tends to h),
    so a pair that never succeeds is worth nothing, as on the sparse path."""
    for h in (1.0, 4.0, 12.0):
        for k in (1, 3, 15, 40):
            assert finite_whittle_index(h, p, k) <= k * p * h + 1e-9  # bisection to 1e-10
    core = _hand_core(AOI)
    zero = np.zeros_like(LINK)
    for name in ("whittle", "whittle-horizon"):
        assert np.all(make_weight(name).score(core, zero) == 0.0)
        tiny = make_weight(name).score(core, LINK * 1e-9)
        assert np.all(tiny <= SC.episode_slots * SC.poll_capacity * LINK * 1e-9
                      * AOI[:, None, :] / SC.slot * (1 + 1e-9))
    assert np.all(whittle_index(AOI / SC.slot, np.zeros(3)) == AOI / SC.slot)  # uncapped: h


def test_the_finite_horizon_index_leaves_k_p_h_past_its_range():
    """Past k = h + 1 a later poll pays and the index drops below k p h (p = 1, h = 10: the
    DP gives 75 at k = 20 against k p h = 200 and the infinite-horizon 55)."""
    assert finite_whittle_index(10.0, 1.0, 20) == pytest.approx(75.0, rel=1e-6)


def _old_matching(core):
    """The matching rule before the weights (p A, Hungarian per episode, I <= J)."""
    link = core.p_link(core.distances())
    resid = core.residual_age()
    sensor = np.empty((core.batch_size, core.num_uavs), dtype=np.int64)
    for e in range(core.batch_size):
        rows, cols = linear_sum_assignment(link[e] * resid[e], maximize=True)
        sensor[e, rows] = cols
    return sensor


class _OldMatching:
    name = "old-matching"

    def reset(self, core, rng):
        pass

    def act(self, core):
        zero = np.zeros((core.batch_size, core.num_uavs))
        return zero, zero, _old_matching(core)


def test_linear_reproduces_the_matching_scores_before_the_weights_exactly():
    sc = Scenario(num_uavs=6, num_sensors=30, area=1500.0, episode_slots=15)
    new = evaluate(make_heuristic("matching", HeuristicConfig(matching_weight="linear")), sc,
                   8, seed=5)
    old = evaluate(_OldMatching(), sc, 8, seed=5)
    np.testing.assert_array_equal(new.avg_aoi, old.avg_aoi)
    # and the default weight is another rule on these unequal links
    assert not np.array_equal(evaluate(make_heuristic("matching"), sc, 8, seed=5).avg_aoi,
                              old.avg_aoi)


def test_the_setting_names_the_registry_and_refuses_others():
    assert HeuristicConfig().matching_weight == DEFAULT_WEIGHT == "maxweight"
    for name in WEIGHT_NAMES:
        assert make_heuristic("matching", HeuristicConfig(matching_weight=name)).weight.name \
            == name
    with pytest.raises(UserInputError, match="matching_weight.*linear, maxweight"):
        HeuristicConfig(matching_weight="quadratic")
    with pytest.raises(ValueError, match="unknown assignment weight 'quadratic'"):
        make_weight("quadratic")


def test_the_cli_refuses_an_unknown_weight_in_one_line(capsys):
    from rl.cli import main

    assert main(["--algo", "matching", "--out", "/nonexistent/never", "--set",
                 "heuristics.matching_weight=quadratic"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "matching_weight" in err and "Traceback" not in err


def test_train_rl_trains_a_learner_on_the_weight_it_is_given(tmp_path):
    """``--set heuristics.matching_weight`` reaches the learner's features: its config.toml
    (what --resume reads back) and policy.pt record it, and the evaluation is the restored
    policy's; the drivers that train with the default refuse another weight."""
    from rl.cli import main
    from rl.learned import load_policy
    from rl.train_run import resolve_configs

    out = tmp_path / "linear"
    assert main(["--algo", "mfhppo", "--out", str(out), "--set", "num_uavs=2", "--set",
                 "num_sensors=4", "--set", "episode_slots=6", "--set", "ppo.hidden=16",
                 "--set", "ppo.lstm_hidden=8", "--set", "ppo.num_envs=2", "--set",
                 "ppo.seq_len=3", "--set", "ppo.num_minibatches=1", "--set", "ppo.epochs=1",
                 "--set", "heuristics.matching_weight=linear", "--train-episodes", "2",
                 "--eval-episodes", "3", "--no-progress"]) == 0
    assert 'matching_weight = "linear"' in (out / "config.toml").read_text()
    policy, scenario = load_policy(out)
    assert policy.weight.name == "linear"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["avg_aoi_mean"] == pytest.approx(evaluate(policy, scenario, 3,
                                                             scenario.seed).mean, rel=1e-12)
    with pytest.raises(UserInputError, match="reaches a learner through train-rl only"):
        resolve_configs("mfhppo", "default", None, ["heuristics.matching_weight=whittle"])


# the relaxation index scores from its episode's own duals (reset first): its unit is the
# episode's largest score by construction (tests/test_relaxation_index.py runs it)
@pytest.mark.parametrize("name", [n for n in WEIGHT_NAMES if n != "relaxation"])
def test_the_assignment_features_stay_in_unit_range_whatever_the_weight(name):
    """At the largest ages an episode reaches and perfect links no score passes the weight's
    unit, and on a seeded run the price, slack and surplus features lie in [0, 1]."""
    sc = Scenario(num_uavs=4, num_sensors=12, episode_slots=8)
    weight = make_weight(name)
    worst = _hand_core(np.full((2, 12), sc.initial_aoi_max + sc.horizon), sc, t=0)
    score = weight.score(worst, np.ones((2, 4, 12)))
    assert score.max() <= feature_unit(weight, worst, score) * (1 + 1e-12)
    core = SwarmCore(sc, 3)
    core.reset(np.random.default_rng(1))
    weight.reset(core)
    policy = Matching(weight=name)
    policy.reset(core, np.random.default_rng(0))
    for _ in range(sc.episode_slots - 1):
        obs = sensor_observation(core, weight=weight)
        rows, ctx = split_sensor_observation(obs, sc.num_sensors)
        for f in ("price", "slack"):
            v = rows[..., SENSOR_FEATURES.index(f)]
            assert v.min() >= 0.0 and v.max() <= 1.0, (f, v.max())
        surplus = ctx[..., CONTEXT_FEATURES.index("surplus")]
        assert surplus.min() >= -1e-6 and surplus.max() <= 1.0
        link = core.p_link(core.distances())
        score = weight.score(core, link)
        if core.state.t == 0:  # the initial ages, up to initial_aoi_max: not scaled away
            assert (score / feature_unit(weight, core, score)).max() > 0.2
        core.step(*policy.act(core))


def test_a_weight_outside_the_registry_is_scaled_by_its_largest_score():
    class Doubled:
        name = "doubled"

        def reset(self, core):
            pass

        def score(self, core, link):
            return 2.0 * link * core.residual_age()[:, None, :] ** 2

    core = _hand_core(AOI)
    score = Doubled().score(core, LINK)
    np.testing.assert_allclose(feature_unit(Doubled(), core, score)[:, 0, 0], score.max())
    assert set(WEIGHTS) == set(WEIGHT_NAMES)


def test_a_policy_file_without_a_weight_restores_with_linear_features(tmp_path):
    """policy.pt files written before the weights were trained on p A features: they restore
    with ``linear``; new files record theirs."""
    from mfg.runs.config import to_mapping
    from rl.checkpoint import save_checkpoint
    from rl.learned import load_policy
    from rl.mfhppo import PPOTrainer
    from rl.train_config import PPOConfig

    sc = Scenario(num_uavs=2, num_sensors=4, episode_slots=4)
    cfg = PPOConfig(num_envs=2, num_minibatches=1, seq_len=4)
    trainer = PPOTrainer(sc, cfg, 0)
    saved = {"algo": "mfhppo", "scenario": to_mapping(sc), "config": to_mapping(cfg),
             "weights": trainer.weights()}
    (tmp_path / "old").mkdir()
    save_checkpoint(tmp_path / "old" / "policy.pt", saved)
    assert load_policy(tmp_path / "old")[0].weight.name == "linear"
    (tmp_path / "new").mkdir()
    save_checkpoint(tmp_path / "new" / "policy.pt", {**saved, "matching_weight": "whittle"})
    assert load_policy(tmp_path / "new")[0].weight.name == "whittle"
    assert trainer.policy().weight.name == DEFAULT_WEIGHT


def test_sequential_rules_keep_the_linear_weight_by_default():
    """greedy's and circular's sequential max-weight score by ``heuristics.sequential_weight``
    (default ``linear``: the quadratic weights lose there at the paper's scale), the
    assignment rules by ``matching_weight``; either can be set on its own."""
    cfg = HeuristicConfig()
    assert cfg.sequential_weight == "linear" and cfg.matching_weight == "maxweight"
    assert make_heuristic("greedy", cfg).weight.name == "linear"
    assert make_heuristic("circular", cfg).weight.name == "linear"
    assert make_heuristic("greedy", HeuristicConfig(sequential_weight="maxweight")).weight.name \
        == "maxweight"


def test_the_relaxation_index_is_a_registry_entry_matching_can_run():
    """``matching_weight = relaxation``: the one-slot assignment on the bound's own index
    (rl/relaxation_index.py) runs through the same registry and scores real episodes."""
    sc = Scenario(num_uavs=2, num_sensors=6, episode_slots=5, seed=3)
    res = evaluate(make_heuristic("matching", HeuristicConfig(matching_weight="relaxation")),
                   sc, 4, 0)
    assert np.all(np.isfinite(res.avg_aoi)) and res.avg_aoi.min() > 0
