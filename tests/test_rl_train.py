"""Learners end to end: they beat the strongest heuristic they should beat (with a paired
confidence interval over common-random-number episodes), the same seed
gives the same run, and a trained policy loads from its folder."""

import io

import numpy as np
import pytest
import torch

from mfg.runs.intervals import mean_ci95
from mfg.system.scenario import Scenario
from rl.dqn_config import DQNConfig
from rl.evaluate import evaluate
from rl.heuristics import NAMAS
from rl.madqn import DQNTrainer
from rl.methods import make_heuristic
from rl.mfhppo import PPOTrainer
from rl.train_config import PPOConfig

torch.set_num_threads(1)
SMALL = Scenario(num_uavs=4, num_sensors=10, area=500.0, seed=3)


def test_mfhppo_learns_the_assignment_without_messages():
    """The CI learning test: default config, 160 training episodes (13 s at load 1.6, 26 s at
    load 8, where the earlier test's 480 episodes took 55 s). Each UAV computes the slot's
    max-weight assignment from what it observes (rl/sensor_obs.py), so the learner must
    come within 10% of the matching heuristic (paired 95% CI over common-random-number
    episodes: ours - 1.1 matching < 0; measured 2.057 against 2.027 s, -0.172 ± 0.005) and
    beat circular max-weight (3.32 s), the strongest rule of a UAV that decides from its own
    links alone, with 95% confidence."""
    trainer = PPOTrainer(SMALL, PPOConfig(), seed=SMALL.seed)
    while trainer.episodes_done < 160:
        trainer.iterate()
    ours = evaluate(trainer.policy(), SMALL, 200, seed=11)
    for name, factor in (("matching", 1.1), ("circular", 1.0)):
        other = evaluate(make_heuristic(name), SMALL, 200, seed=11)
        diff, half = mean_ci95(ours.avg_aoi - factor * other.avg_aoi)
        assert diff + half < 0, (name, ours.mean, other.mean)


def test_madqn_learns():
    """The repaired MADQN (sensor-scoring Q head, difference reward) learns: clearly below its
    untrained network, and below NAMAS with 95% confidence on common-random-number episodes
    (about 4.0 s against NAMAS's 6.1 s after 320 episodes; circular max-weight, which flies the
    same circles, scores 3.3 s)."""
    trainer = DQNTrainer(SMALL, DQNConfig(), seed=SMALL.seed, episodes=320)
    before = evaluate(trainer.policy(), SMALL, 100, seed=11)
    while trainer.episodes_done < 320:
        trainer.iterate()
    after = evaluate(trainer.policy(), SMALL, 100, seed=11)
    diff, half = mean_ci95(after.avg_aoi - before.avg_aoi)
    assert diff + half < 0 and after.mean < 0.75 * before.mean, (after.mean, before.mean)
    namas = evaluate(NAMAS(), SMALL, 100, seed=11)
    diff, half = mean_ci95(after.avg_aoi - namas.avg_aoi)
    assert diff + half < 0, (after.mean, namas.mean)  # below NAMAS with 95% confidence
    assert after.mean < 0.85 * namas.mean, (after.mean, namas.mean)  # by a clear margin


TINY = Scenario(num_uavs=3, num_sensors=5, area=400.0, episode_slots=8, seed=1)


@pytest.mark.parametrize("make", [
    lambda seed: PPOTrainer(TINY, PPOConfig(hidden=16, lstm_hidden=8, num_envs=2, seq_len=4,
                                            num_minibatches=2, epochs=2), seed),
    lambda seed: PPOTrainer(TINY, PPOConfig(hidden=16, use_lstm=False, mean_field=False,
                                            shared=True, num_envs=2, epochs=2, seq_len=8,
                                            num_minibatches=2),
                            seed),
    lambda seed: PPOTrainer(TINY, PPOConfig(arch="flat", shared=False, reward="team",
                                            value_norm=False, hidden=16, lstm_hidden=8,
                                            num_envs=2, seq_len=4, num_minibatches=2,
                                            epochs=2), seed),
    lambda seed: DQNTrainer(TINY, DQNConfig(hidden=16, num_envs=2, learning_starts=16,
                                            batch_size=8, train_every=1, target_update=3),
                            seed, 12),
], ids=["mfhppo", "ppo", "mfhppo-literal", "madqn"])
def test_same_seed_same_run_and_state_round_trip(make):
    def rows(tr, n):
        return [{k: v for k, v in tr.iterate().items() if k not in ("agent_steps_per_s",
                                                                     "seconds")}
                for _ in range(n)]

    a, b = make(5), make(5)
    first = rows(a, 3)
    assert first == rows(b, 3)
    assert first != rows(make(6), 3)
    # Loading a trainer's state into a fresh one continues exactly as the original does.
    c = make(7)
    rows(c, 1)
    buf = io.BytesIO()  # through bytes, as a checkpoint on disk: nothing shared with ``a``
    torch.save(a.state_dict(), buf)
    buf.seek(0)
    c.load_state_dict(torch.load(buf, weights_only=False))
    assert rows(a, 2) == rows(c, 2)


def test_link_observation_option():
    """ppo.link_obs appends p_link(distance) from each UAV to every sensor; the policy built
    from a trainer with it acts on the same extended observation."""
    from rl.core import SwarmCore
    from rl.observation import flat_observation

    core = SwarmCore(TINY, 3)
    core.reset(np.random.default_rng(0))
    base = torch.from_numpy(flat_observation(core)).permute(1, 0, 2)[None]
    ext = torch.from_numpy(flat_observation(core, link_obs=True)).permute(1, 0, 2)[None]
    assert ext.shape[-1] == base.shape[-1] + TINY.num_sensors
    assert torch.equal(ext[..., :base.shape[-1]], base)
    d = np.linalg.norm(core.state.pos[1, 2] - core.sensors[3])
    assert float(ext[0, 2, 1, base.shape[-1] + 3]) == pytest.approx(float(core.p_link(d)),
                                                                    rel=1e-6)
    trainer = PPOTrainer(TINY, PPOConfig(arch="flat", hidden=16, lstm_hidden=8, num_envs=2,
                                         seq_len=8, num_minibatches=1, epochs=1,
                                         link_obs=True), 0)
    trainer.iterate()
    res = evaluate(trainer.policy(), TINY, 4, seed=0)
    assert np.isfinite(res.mean)
