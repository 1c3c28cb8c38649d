"""The BenchMARL peer at equal budget (rl.benchmarl_task.matched_batch; the optional benchmarl
extra, skipped without it): BenchMARL's own counters of a matched experiment give the
collections, epochs and gradient steps per episode that our MF-HPPO's update loop makes on
the same scenario, at I = 5 and I = 30; a config that does not fit the scenario is refused;
and a short matched run really takes that many steps on frames of whole episodes."""

from __future__ import annotations

import pytest

pytest.importorskip("benchmarl", reason="the benchmarl extra: pip install -e '.[benchmarl]'")

from dataclasses import replace  # noqa: E402

import torch  # noqa: E402
from benchmarl.experiment.callback import Callback  # noqa: E402

from mfg.runs.config import UserInputError  # noqa: E402
from mfg.system.scenario import Scenario  # noqa: E402
from rl.benchmarl_task import (  # noqa: E402
    build_experiment,
    experiment_config,
    matched_batch,
    run_batch,
)
from rl.methods import BENCHMARL_ALGOS, VARIANTS  # noqa: E402
from rl.train_config import PPOConfig  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning")


def ours_per_episode(scenario: Scenario, cfg: PPOConfig) -> tuple[float, float, int]:
    """(collections, gradient steps, epochs) per episode of our learner, counted as
    rl.mfhppo.PPOTrainer.update loops (no KL stop): each of ``epochs`` passes steps once per
    chunk of the rollout's sequences."""
    slots = scenario.episode_slots
    sequences = slots // cfg.sequence_length(slots) * cfg.num_envs
    per_pass = len(torch.randperm(sequences).chunk(cfg.num_minibatches))
    return 1 / cfg.num_envs, cfg.epochs * per_pass / cfg.num_envs, cfg.epochs


def theirs_per_episode(scenario: Scenario, cfg: PPOConfig, tmp_path) -> tuple[float, float, int]:
    """The same counted by BenchMARL's ExperimentConfig (what its training loop reads)."""
    slots = scenario.episode_slots
    exp = experiment_config(100, slots, tmp_path, matched_batch(scenario, cfg))
    collections = slots / exp.collected_frames_per_batch(True)
    per_pass = -(-exp.train_batch_size(True) // exp.train_minibatch_size(True))
    epochs = exp.n_optimizer_steps(True)
    return collections, collections * epochs * per_pass, epochs


@pytest.mark.parametrize("settings", [{"num_uavs": 5, "num_sensors": 100},
                                      {"num_uavs": 30, "num_sensors": 400, "episode_slots": 60}])
@pytest.mark.parametrize("ppo", [{}, {"num_envs": 8, "num_minibatches": 3},
                                 {"num_envs": 2, "seq_len": 10, "epochs": 6}])
def test_matched_updates_per_episode_equal_ours(settings, ppo, tmp_path):
    scenario, cfg = Scenario(**settings), replace(PPOConfig(), **ppo)
    assert theirs_per_episode(scenario, cfg, tmp_path) == pytest.approx(
        ours_per_episode(scenario, cfg))


def test_default_learner_makes_two_steps_per_episode_at_the_paper_scale(tmp_path):
    """The numbers of docs/rl.md's table: 8 episodes per collection, 4 epochs of 4 minibatches
    of 80 frames; BenchMARL's default batch is one collection of 150 episodes."""
    scenario = Scenario(num_uavs=20, num_sensors=100)
    batch = matched_batch(scenario)
    assert (batch.frames_per_batch, batch.n_envs, batch.epochs, batch.minibatch_size) == (
        320, 8, 4, 80)
    assert batch.per_episode(40) == (1 / 8, 2.0)
    default = experiment_config(100, 40, tmp_path)
    assert default.collected_frames_per_batch(True) == 6000 == 150 * 40


def test_a_config_that_does_not_fit_the_scenario_is_refused():
    scenario = Scenario(num_uavs=5, num_sensors=100)
    with pytest.raises(UserInputError, match="num_minibatches = 9 exceeds the 8 sequences"):
        matched_batch(scenario, replace(PPOConfig(), num_minibatches=9))
    with pytest.raises(UserInputError, match="seq_len = 7 must divide episode_slots = 40"):
        matched_batch(scenario, replace(PPOConfig(), seq_len=7))
    with pytest.raises(ValueError, match="algo = 'mappo-large': expected one of"):
        run_batch("mappo-large", scenario)


def test_every_benchmarl_variant_names_a_run_with_a_batch():
    for v in VARIANTS.values():
        if v.algo in BENCHMARL_ALGOS:
            _, batch = run_batch(v.algo, Scenario(num_uavs=3, num_sensors=5))
            assert (batch is not None) == v.algo.endswith("-matched")
            assert ("our updates per episode" in v.label) == (batch is not None)


class _Counter(Callback):
    def __init__(self) -> None:
        super().__init__()
        self.frames: list[int] = []
        self.steps = 0

    def on_batch_collected(self, batch) -> None:
        self.frames.append(batch.numel())  # the env's batch (envs x slots), agents inside

    def on_train_step(self, batch, group: str) -> None:
        self.steps += 1


def test_a_short_matched_run_steps_as_ours(tmp_path):
    """Two collections of a matched MAPPO on a small scenario: frames of whole episodes (not
    x I) and the gradient steps our loop would take."""
    scenario = Scenario(num_uavs=3, num_sensors=5, episode_slots=6)
    cfg = replace(PPOConfig(), num_envs=2, seq_len=3, num_minibatches=3, epochs=2)
    counter = _Counter()
    build_experiment("mappo-matched", scenario, 4, 0, tmp_path, [counter], cfg).run()
    assert counter.frames == [2 * 6, 2 * 6]
    collections, steps, _ = ours_per_episode(scenario, cfg)
    assert counter.steps == steps * 4


def test_our_count_is_what_our_update_loop_does():
    """ours_per_episode against rl.mfhppo's loop itself (optimizer steps counted, no KL stop)."""
    from rl.mfhppo import PPOTrainer

    scenario = Scenario(num_uavs=3, num_sensors=5, episode_slots=6)
    cfg = replace(PPOConfig(), num_envs=2, seq_len=3, num_minibatches=3, epochs=2,
                  target_kl=0.0)
    trainer = PPOTrainer(scenario, cfg, 0)
    steps, step = [], trainer.opt.step
    trainer.opt.step = lambda *a, **k: (steps.append(1), step(*a, **k))[1]
    trainer.iterate()
    trainer.iterate()
    _, per_episode, _ = ours_per_episode(scenario, cfg)
    assert len(steps) == per_episode * 2 * cfg.num_envs
