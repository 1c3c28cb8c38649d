"""A short ``train-rl`` run writes TensorBoard event files (rl/training.py) that TensorBoard's
own reader parses: the learner's scalars are there, at increasing episode counts, with the
values of ``metrics.csv``."""

from __future__ import annotations

import csv

import pytest

from rl.cli import main

pytest.importorskip("tensorboard", reason="tensorboard is in the dev extras")

SMALL = ["--set", "num_uavs=2", "--set", "num_sensors=4", "--set", "episode_slots=6",
         "--set", "ppo.num_envs=4", "--set", "ppo.seq_len=6", "--set", "ppo.num_minibatches=1"]


def test_train_rl_writes_readable_tensorboard_scalars(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out = tmp_path / "run"
    assert main(["--algo", "mfhppo", "--out", str(out), "--train-episodes", "12", "--seed", "1",
                 "--eval-episodes", "2", "--no-progress", *SMALL]) == 0
    events = list((out / "tensorboard").glob("events.out.tfevents.*"))
    assert len(events) == 1
    acc = EventAccumulator(str(out / "tensorboard"))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"avg_aoi", "return", "pg_loss", "v_loss", "entropy", "approx_kl"} <= tags
    rows = list(csv.DictReader((out / "metrics.csv").read_text(encoding="utf-8").splitlines()))
    for tag in ("avg_aoi", "pg_loss"):
        scalars = acc.Scalars(tag)
        steps = [s.step for s in scalars]
        assert steps == [4, 8, 12]  # one point per iteration of 4 episodes, increasing
        assert [s.value for s in scalars] == pytest.approx([float(r[tag]) for r in rows],
                                                           rel=1e-5)
