"""The sensor-centric learner's parts: the observation's layout and values, the difference
reward against a brute-force counterfactual, the network's permutation equivariance, the
conditional hybrid log-probability against torch.distributions, the recorded-state sequences,
value normalisation and the announce-and-revise rounds."""

import numpy as np
import pytest
import torch
from shaping_checks import assert_shaping_telescopes

from mfg.system.scenario import Scenario
from rl.buffer import Rollout, to_sequences
from rl.core import SwarmCore
from rl.indices import WEIGHT_NAMES
from rl.mfhppo import PPOTrainer
from rl.ppo import RunningMeanStd
from rl.ppo_policy import act
from rl.sensor_net import SensorActorCritic
from rl.sensor_obs import (
    CONTEXT_FEATURES,
    SENSOR_FEATURES,
    difference_reward,
    obs_size,
    sensor_observation,
)
from rl.train_config import PPOConfig

torch.set_num_threads(1)
SC = Scenario(num_uavs=4, num_sensors=7, area=500.0, episode_slots=8, seed=2)
F, C = len(SENSOR_FEATURES), len(CONTEXT_FEATURES)


def _core(batch=3, scenario=SC, seed=0, slots=2):
    core = SwarmCore(scenario, batch)
    rng = np.random.default_rng(seed)
    core.reset(rng)
    for _ in range(slots):  # some history: last polls, speeds and headings
        shape = (batch, scenario.num_uavs)
        core.step(rng.uniform(-3, 3, shape), rng.uniform(0, scenario.v_max, shape),
                  rng.integers(0, scenario.num_sensors, shape))
    return core


def test_observation_layout_and_values():
    core = _core()
    obs = sensor_observation(core)
    b, i, j = 2, 3, 5
    assert obs.shape == (3, SC.num_uavs, obs_size(SC.num_sensors)) and obs.dtype == np.float32
    row = dict(zip(SENSOR_FEATURES, obs[b, i, j * F:(j + 1) * F], strict=True))
    ctx = dict(zip(CONTEXT_FEATURES, obs[b, i, SC.num_sensors * F:], strict=True))
    st, scale = core.state, core.aoi_scale
    d = np.linalg.norm(core.sensors[j] - st.pos[b, i])
    assert row["age"] == pytest.approx(st.aoi[b, j] / scale, rel=1e-6)
    assert row["link"] == pytest.approx(float(core.p_link(d)), rel=1e-6)
    assert row["gain"] == pytest.approx(float(core.p_link(d)) * st.aoi[b, j] / scale, rel=1e-5)
    assert row["dx"] == pytest.approx((core.sensors[j, 0] - st.pos[b, i, 0]) / SC.area,
                                      rel=1e-5)
    assert row["dist"] == pytest.approx(d / SC.area, rel=1e-5)
    closer = sum(np.linalg.norm(core.sensors[j] - st.pos[b, k]) < d for k in range(SC.num_uavs))
    assert row["closer"] == pytest.approx(closer / (SC.num_uavs - 1))
    others = sum(st.sensor[b, k] == j for k in range(SC.num_uavs) if k != i)
    assert row["others"] == pytest.approx(others / (SC.num_uavs - 1))
    assert ctx["x"] == pytest.approx(st.pos[b, i, 0] / SC.area, rel=1e-6)
    assert ctx["t"] == pytest.approx(st.t / SC.episode_slots)
    assert ctx["own_speed"] == pytest.approx(st.speed[b, i] / SC.v_max, rel=1e-6)



def test_a_speed_below_float32s_range_observes_as_zero():
    """A network whose speed output saturates flies at e.g. 1e-50 v_max: its observation says
    0, with no floating-point error (the tests raise on underflow)."""
    core = _core()
    core.state.speed[0, 1] = 1e-50 * SC.v_max
    obs = sensor_observation(core)
    own_speed = SC.num_sensors * F + CONTEXT_FEATURES.index("own_speed")
    assert obs[0, 1, own_speed] == 0.0 and np.all(np.isfinite(obs))

def _best_total(weight):
    """The max-weight assignment's total weight of a (I, J) matrix (rows to distinct columns)."""
    from scipy.optimize import linear_sum_assignment

    rows, cols = linear_sum_assignment(weight, maximize=True)
    return weight[rows, cols].sum()


def test_assignment_prices_are_the_marginal_values_against_brute_force():
    """The least dual prices of the assignment: every UAV's surplus is its marginal value
    W* - W*_{-i} (re-solved without it), the price of its sensor its VCG payment (what the
    others lose), the slack >= 0 and 0 on its own sensor, and a sensor nobody holds is free."""
    from rl.heuristics import matching_schedule
    from rl.sensor_obs import assignment_prices

    rng = np.random.default_rng(7)
    b, n, j = 5, 6, 9
    resid = rng.uniform(0.0, 40.0, (b, j))
    link = rng.uniform(0.0, 1.0, (b, n, j)) ** 3  # unequal links: prices that bind
    weight = link * resid[:, None, :]
    sensor = matching_schedule(weight, link)
    price, surplus, slack = assignment_prices(weight, sensor)
    assert (price > 0).any() and (slack >= 0).all()
    for e in range(b):
        total = _best_total(weight[e])
        assert weight[e, np.arange(n), sensor[e]].sum() == pytest.approx(total)
        free = np.setdiff1d(np.arange(j), sensor[e])
        np.testing.assert_array_equal(price[e, free], 0.0)
        for i in range(n):
            without = _best_total(np.delete(weight[e], i, axis=0))
            assert surplus[e, i] == pytest.approx(total - without, abs=1e-9)
            assert price[e, sensor[e, i]] == pytest.approx(
                without - (total - weight[e, i, sensor[e, i]]), abs=1e-9)
            assert slack[e, i, sensor[e, i]] == pytest.approx(0.0, abs=1e-9)


# the stateless weights (the relaxation index needs its episode's reset: test_indices runs it)
@pytest.mark.parametrize("name", [None, *(n for n in WEIGHT_NAMES if n != "relaxation")])
def test_the_assigned_feature_is_the_matching_heuristics_poll(name):
    """Polling the sensor marked ``assigned`` is the matching heuristic of the same weight
    (None: the default), slot for slot; the price, slack and surplus features are the
    assignment's duals in the weight's unit."""
    from rl.heuristics import Matching
    from rl.indices import DEFAULT_WEIGHT, feature_unit, make_weight
    from rl.sensor_obs import assignment_prices

    core = _core()
    chosen = make_weight(name or DEFAULT_WEIGHT)
    obs = sensor_observation(core, weight=None if name is None else chosen)
    rows = obs[..., :SC.num_sensors * F].reshape(3, SC.num_uavs, SC.num_sensors, F)
    assigned = rows[..., SENSOR_FEATURES.index("assigned")]
    np.testing.assert_array_equal(assigned.sum(-1), 1.0)
    policy = Matching() if name is None else Matching(weight=name)
    policy.reset(core, np.random.default_rng(0))
    sensor = policy.act(core)[2]
    np.testing.assert_array_equal(assigned.argmax(-1), sensor)
    link = core.p_link(core.distances())
    score = chosen.score(core, link)
    weight = score / feature_unit(chosen, core, score)
    if chosen.name == "linear":  # the features before the weights, exactly
        np.testing.assert_array_equal(weight, link * core.residual_age()[:, None, :]
                                      / core.aoi_scale)
    price, surplus, slack = assignment_prices(weight, sensor)
    np.testing.assert_allclose(rows[..., SENSOR_FEATURES.index("price")],
                               np.broadcast_to(price[:, None], slack.shape), atol=1e-6)
    np.testing.assert_allclose(rows[..., SENSOR_FEATURES.index("slack")], slack, atol=1e-6)
    np.testing.assert_allclose(obs[..., SC.num_sensors * F + CONTEXT_FEATURES.index("surplus")],
                               surplus, atol=1e-6)


def test_assignment_groups_not_chosen_are_masked_out():
    """``ppo.assignment = none`` hides the assignment's features from the network: changing
    them changes nothing; with 'assigned' the network reads the mark."""
    obs = torch.from_numpy(sensor_observation(_core())).double().permute(1, 0, 2)[None]
    rows = obs[..., :SC.num_sensors * F].reshape(*obs.shape[:3], SC.num_sensors, F).clone()
    rows[..., [SENSOR_FEATURES.index(f) for f in ("assigned", "price", "slack")]] = 0.5
    other = torch.cat([rows.flatten(-2), obs[..., SC.num_sensors * F:]], -1)
    other[..., SC.num_sensors * F + CONTEXT_FEATURES.index("surplus")] = 0.5
    for groups, same in (((), True), (("assigned",), False), (("prices",), False)):
        net = _net(assignment=groups)
        state = tuple(s.double() for s in net.initial_state(3))
        with torch.no_grad():
            d1, v1, _ = net(obs, state)
            d2, v2, _ = net(other, state)
        assert torch.allclose(d1.logits, d2.logits) == same, groups


def test_outbid_marks_a_better_link_among_the_others_claims():
    core = _core(batch=1)
    link = core.p_link(np.linalg.norm(core.sensors[None, None] - core.state.pos[:, :, None],
                                      axis=-1))
    choice = np.zeros((1, SC.num_uavs), dtype=np.int64)  # everyone claims sensor 0
    obs = sensor_observation(core, choice=choice)
    outbid = obs[0, :, SENSOR_FEATURES.index("outbid")]  # sensor 0's column
    best = int(np.argmax(link[0, :, 0]))
    for i in range(SC.num_uavs):
        assert outbid[i] == (0.0 if i == best else 1.0)
    others = obs[0, :, SENSOR_FEATURES.index("others")]
    np.testing.assert_allclose(others, 1.0)


def test_difference_reward_is_the_exact_one_slot_counterfactual():
    """Against a loop: the sum of ages after the slot without UAV i's delivery, minus with."""
    sc = Scenario(num_uavs=6, num_sensors=5, area=300.0, seed=4, sampling_rate=0.3)
    core = _core(batch=5, scenario=sc, seed=1)
    removable = core.residual_age()
    aoi0, s0 = core.state.aoi.copy(), core.state.sample_age.copy()
    rng = np.random.default_rng(3)
    sensor = rng.integers(0, 5, (5, 6))  # 6 UAVs on 5 sensors: some double deliveries
    res = core.step(np.zeros((5, 6)), np.zeros((5, 6)), sensor)
    r = difference_reward(removable, sensor, res.success, core.aoi_scale)

    def ages_after(success):
        out = aoi0 + sc.slot
        for b in range(5):
            for i in range(6):
                if success[b, i]:
                    out[b, sensor[b, i]] = s0[b, sensor[b, i]] + sc.slot
        return out.sum(axis=1)

    with_all = ages_after(res.success)
    assert res.success.sum() > 0 and (r == 0).any() and (r > 0).any()
    for i in range(6):
        without = res.success.copy()
        without[:, i] = False
        np.testing.assert_allclose(r[:, i] * core.aoi_scale, ages_after(without) - with_all,
                                   atol=1e-9)


def _net(**kw):
    torch.manual_seed(0)
    return SensorActorCritic(SC.num_uavs, SC.num_sensors, encoder=8, hidden=12,
                             lstm_hidden=10, **kw).double()


def test_network_is_permutation_equivariant_over_sensors():
    net = _net()
    obs = torch.from_numpy(sensor_observation(_core())).double().permute(1, 0, 2)[None]
    perm = torch.randperm(SC.num_sensors, generator=torch.Generator().manual_seed(1))
    rows = obs[..., :SC.num_sensors * F].reshape(*obs.shape[:3], SC.num_sensors, F)
    permuted = torch.cat([rows[..., perm, :].flatten(-2), obs[..., SC.num_sensors * F:]], -1)
    state = tuple(s.double() for s in net.initial_state(3))
    with torch.no_grad():
        d1, v1, _ = net(obs, state)
        d2, v2, _ = net(permuted, state)
    torch.testing.assert_close(d2.logits, d1.logits[..., perm])
    torch.testing.assert_close(v2, v1)
    # The continuous head follows its sensor: the same sensor under its new index.
    sensor = torch.zeros(v1.shape, dtype=torch.long)
    inverse = torch.argsort(perm)
    torch.testing.assert_close(d2.mean_given(inverse[sensor]), d1.mean_given(sensor))


def test_conditional_log_prob_matches_torch_distributions():
    net = _net()
    obs = torch.from_numpy(sensor_observation(_core())).double().permute(1, 0, 2)[None]
    state = tuple(s.double() for s in net.initial_state(3))
    with torch.no_grad():
        dist, _, _ = net(obs, state)
        u, sensor = dist.sample(torch.Generator().manual_seed(2))
        mean = dist.mean_given(sensor)
        ref = (torch.distributions.Categorical(logits=dist.logits).log_prob(sensor)
               + torch.distributions.Normal(mean, dist.log_std.exp()).log_prob(u).sum(-1))
        torch.testing.assert_close(dist.log_prob(u, sensor), ref)
        # A different sensor moves the continuous head's mean (it is conditioned on j).
        assert not torch.allclose(dist.mean_given((sensor + 1) % SC.num_sensors), mean)


def test_sensor_net_sequences_resume_from_the_recorded_state():
    net = _net()
    steps, batch = 8, 2
    core = SwarmCore(SC, batch)
    core.reset(np.random.default_rng(5))
    cfg = PPOConfig(encoder=8, hidden=12, lstm_hidden=10)
    state = tuple(s.double() for s in net.initial_state(batch))
    rec = {k: [] for k in ("obs", "h", "c", "value", "logp", "u", "sensor")}
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for _ in range(steps):
            rec["h"].append(state[0])
            rec["c"].append(state[1])
            step = act(net, core, cfg, state, gen)
            state = step["state"]
            core.step(*step["action"])
            for k in ("obs", "value", "logp", "u", "sensor"):
                rec[k].append(step[k][0])
    rec["obs"] = [o.double() for o in rec["obs"]]
    starts = torch.zeros(steps, batch, dtype=torch.bool)
    starts[0] = True
    zeros = torch.zeros(steps, SC.num_uavs, batch, dtype=torch.float64)
    roll = Rollout(reward=zeros, starts=starts, advantages=zeros, returns=zeros,
                   **{k: torch.stack(v) for k, v in rec.items()})
    seqs = to_sequences(roll, 4)
    with torch.no_grad():
        dist, value, _ = net(seqs.obs, (seqs.h0, seqs.c0), seqs.starts)
        logp = dist.log_prob(seqs.u, seqs.sensor)
    torch.testing.assert_close(value, seqs.value)
    torch.testing.assert_close(logp, seqs.logp)


def test_running_mean_std_equals_the_pooled_moments():
    rng = np.random.default_rng(0)
    parts = [rng.normal(3.0, 2.0, size=n) for n in (50, 7, 300)]
    rms = RunningMeanStd(eps=0.0 + 1e-12)
    for p in parts:
        rms.update(torch.from_numpy(p))
    allx = np.concatenate(parts)
    assert rms.mean == pytest.approx(allx.mean(), rel=1e-9)
    assert rms.var == pytest.approx(allx.var(), rel=1e-6)
    x = torch.from_numpy(allx)
    torch.testing.assert_close(rms.denormalise(rms.normalise(x)), x)


def test_myopic_speed_at_its_centre_is_greedys_flight():
    """speed = 'myopic' with u = 0: greedy's heading and speed toward the chosen sensor; the
    raw speed output scales it (2 sigmoid(u_s)), capped at v_max."""
    from rl.actions import env_action
    from rl.heuristics import myopic_flight

    sc = Scenario(num_uavs=4, num_sensors=7, area=2500.0, seed=2)
    core = _core(scenario=sc)
    sensor = torch.from_numpy(np.random.default_rng(0).integers(0, 7, (4, 3)))  # (I, B)
    zero = torch.zeros(4, 3, 2, dtype=torch.float64)
    heading, speed, chosen = env_action(core, zero, sensor, "relative", "myopic")
    ref_heading, ref_speed = myopic_flight(core, sensor.T.numpy())
    np.testing.assert_allclose(heading, ref_heading)
    np.testing.assert_allclose(speed, ref_speed)
    assert (ref_speed > 0).any()  # far sensors on a 2500 m field: greedy flies
    fast = zero.clone()
    fast[..., 1] = 10.0
    _, capped, _ = env_action(core, fast, sensor, "relative", "myopic")
    np.testing.assert_allclose(capped, np.minimum(2.0 * ref_speed, sc.v_max), rtol=1e-4)


def test_potential_shaping_telescopes_to_minus_the_start_potential():
    """Potential-based shaping adds k (gamma Phi(s') - Phi(s)) with Phi = 0 past the horizon:
    over an episode its discounted sum is -k Phi(s_0) for every UAV, whatever was done, and the
    same seed acts the same (the shaping changes rewards, not the rollout)."""
    from rl.sensor_obs import reach_potential

    k, gamma = 0.7, 0.9
    base = dict(encoder=8, hidden=12, lstm_hidden=10, num_envs=3, num_minibatches=1,
                gamma=gamma)
    plain = PPOTrainer(SC, PPOConfig(**base), seed=4)
    shaped = PPOTrainer(SC, PPOConfig(**base, shaping=k), seed=4)
    start = PPOTrainer(SC, PPOConfig(**base), seed=4)
    start.core.reset(start.env_rng)  # the same first state as the two rollouts'
    phi0 = reach_potential(start.core).T  # (I, B)
    assert_shaping_telescopes(plain, shaped, phi0, k, gamma, SC.episode_slots)


def test_update_split_over_groups_of_uavs_is_the_whole_minibatchs_update():
    """``update_pairs`` only splits each minibatch's forward and backward passes over groups of
    UAVs (gradients added): one UAV per pass ends with the weights and statistics of the
    whole minibatch at once, to float rounding."""
    base = dict(encoder=8, hidden=12, lstm_hidden=10, num_envs=4, num_minibatches=2, epochs=2)
    whole = PPOTrainer(SC, PPOConfig(**base), seed=3)
    split = PPOTrainer(SC, PPOConfig(**base, update_pairs=1), seed=3)
    assert len(split._agent_chunks(torch.Size((8, SC.num_uavs, 2)))) == SC.num_uavs
    stats = []
    for tr in (whole, split):
        roll, _ = tr.collect()
        tr.advantages(roll)
        stats.append(tr.update(roll))
    for k in ("pg_loss", "v_loss", "entropy", "approx_kl", "clip_fraction"):
        assert stats[1][k] == pytest.approx(stats[0][k], rel=1e-4, abs=1e-6), k
    for (name, a), b in zip(whole.net.state_dict().items(), split.net.state_dict().values(),
                            strict=True):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-5, msg=name)


def test_arrive_speed_never_flies_past_the_chosen_sensor():
    """speed = 'arrive': the free speed v_max sigmoid(u_s), capped at the chosen sensor's
    distance per slot (the matching flight's rule), so a UAV heading for it stops on it."""
    from rl.actions import env_action

    core = _core(scenario=Scenario(num_uavs=4, num_sensors=7, area=2500.0, seed=2))
    sensor = torch.from_numpy(np.random.default_rng(0).integers(0, 7, (4, 3)))  # (I, B)
    core.state.pos[0, 0] = core.sensors[sensor[0, 0]] + 2.0  # one UAV beside its sensor
    dist = np.linalg.norm(core.sensors[sensor.T.numpy()] - core.state.pos, axis=-1)
    for raw in (-2.0, 0.0, 10.0):
        u = torch.zeros(4, 3, 2, dtype=torch.float64)
        u[..., 1] = raw
        _, free, _ = env_action(core, u, sensor, "relative", "free")
        heading, arrive, _ = env_action(core, u, sensor, "relative", "arrive")
        np.testing.assert_allclose(arrive, np.minimum(free, dist / core.scenario.slot))
    assert arrive[0, 0] < free[0, 0] and (arrive == free).sum() == arrive.size - 1
    delta = core.sensors[sensor.T.numpy()] - core.state.pos
    np.testing.assert_allclose(heading, np.arctan2(delta[..., 1], delta[..., 0]))


@pytest.mark.parametrize("arch", ["sensor", "flat"])
def test_heading_log_std_starts_the_heading_noise_apart_from_the_speed(arch):
    from rl.ppo_policy import build_network

    net = build_network(SC, PPOConfig(arch=arch, heading_log_std=-1.5, init_log_std=-0.5,
                                      **({"shared": True} if arch == "flat" else {})))
    torch.testing.assert_close(net.log_std.detach().reshape(-1, 2)[0],
                               torch.tensor([-1.5, -0.5]))


def test_bad_motion_settings_exit_2_with_one_line(tmp_path, capsys):
    from rl.cli import main

    for pair, fragment in (("ppo.heading_log_std=9", "heading_log_std = 9.0 is out of range"),
                           ("ppo.speed=warp", "speed = 'warp' is not allowed")):
        assert main(["--algo", "mfhppo", "--out", str(tmp_path / "o"), "--no-progress",
                     "--set", pair]) == 2
        err = capsys.readouterr().err
        assert fragment in err and err.count("\n") == 1, err
    assert list(tmp_path.iterdir()) == []
