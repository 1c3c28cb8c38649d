"""The run API's learner runs look their learner up in the registry once (issue 38): the
entry resolved with the run's settings is what the run, its trainer and the discrete variant's
trainer use, not a name looked up again at every stage."""

from __future__ import annotations

import json

import rl.methods
from rl.methods import learner
from rl.train_config import PPOConfig
from rl.train_run import TrainOptions, make_trainer, resolve_configs

TINY = (("num_uavs", 2), ("num_sensors", 6), ("episode_slots", 8), ("ppo.guide", "none"),
        ("ppo.encoder", 8), ("ppo.hidden", 16), ("ppo.lstm_hidden", 16),
        ("ppo.num_envs", 4), ("ppo.num_minibatches", 2))


class CountingRegistry(dict):
    """rl.methods.METHODS, counting the look-ups of each name."""

    def __init__(self, methods):
        super().__init__(methods)
        self.asked: dict[str, int] = {}

    def get(self, name, default=None):
        self.asked[name] = self.asked.get(name, 0) + 1
        return super().get(name, default)

    def __getitem__(self, name):
        self.asked[name] = self.asked.get(name, 0) + 1
        return super().__getitem__(name)


def test_a_train_rl_learner_run_looks_its_learner_up_once(tmp_path, monkeypatch):
    from rl.train_command import train_learner  # torch

    registry = CountingRegistry(rl.methods.METHODS)
    monkeypatch.setattr(rl.methods, "METHODS", registry)
    out = tmp_path / "run"
    assert train_learner(TrainOptions("mfhppo", out, train_episodes=4, eval_episodes=2,
                                      progress=False, settings=TINY)) == 0
    assert json.loads((out / "summary.json").read_text())["training_episodes"] == 4
    assert registry.asked.get("mfhppo") == 1, registry.asked


def test_the_discrete_variants_trainer_takes_the_entry_it_is_given(monkeypatch):
    entry = learner("mfhppo")
    scenario, cfg = resolve_configs(entry, "default", settings=dict(TINY))
    assert isinstance(cfg, PPOConfig)
    registry = CountingRegistry(rl.methods.METHODS)
    monkeypatch.setattr(rl.methods, "METHODS", registry)
    trainer = make_trainer(entry, scenario, cfg, 4, discrete=True)
    assert type(trainer.core).__name__ == "FixedMotionCore"
    assert registry.asked == {}
