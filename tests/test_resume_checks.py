"""issue 23, rows 6 and 12: a checkpoint is trusted on ``--resume`` only when it records the
run it belongs to and that run's settings equal the resuming run's (another scenario's
checkpoint, an edited ``config.toml``, another learner's checkpoint are refused), and when its
state fits the trainer (shapes, keys, numpy tags); every refusal is one line, exit 2."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch

import rl.train_command
from rl.checkpoint import load_checkpoint, save_checkpoint
from rl.cli import main as train_main

PPO = ["--set", "ppo.hidden=8", "--set", "ppo.lstm_hidden=4", "--set", "ppo.num_envs=2",
       "--set", "ppo.num_minibatches=1"]
DQN = ["--set", "madqn.hidden=8", "--set", "madqn.encoder=4", "--set", "madqn.buffer_size=64",
       "--set", "madqn.batch_size=8", "--set", "madqn.learning_starts=0"]
SMALL = ["--set", "num_sensors=4", "--set", "episode_slots=4", "--set", "area=300"]


def _interrupted(tmp_path: Path, name: str, algo: str, sets: list[str], monkeypatch,
                 uavs: int = 2) -> Path:
    """A run that trained (checkpoint written) and was stopped before its results: its
    training folder ``.NAME.training``."""
    def stop(*_a, **_k):
        raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(rl.train_command, "write_results", stop)
        code = train_main(["--algo", algo, *sets, *SMALL, "--set", f"num_uavs={uavs}",
                           "--train-episodes", "2", "--eval-episodes", "2", "--no-progress",
                           "--out", str(tmp_path / name)])
    assert code == 130
    work = tmp_path / f".{name}.training"
    assert (work / "checkpoint.pt").is_file()
    return work


def _resume(tmp_path: Path, name: str, algo: str, capsys) -> tuple[int, str]:
    capsys.readouterr()
    code = train_main(["--algo", algo, "--resume", "--no-progress", "--out",
                       str(tmp_path / name)])
    return code, capsys.readouterr().err


def _refused(code: int, err: str, *words: str) -> None:
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, err


def test_a_checkpoint_of_another_scenario_is_refused(tmp_path, monkeypatch, capsys):
    big = _interrupted(tmp_path, "big", "ppo", PPO, monkeypatch, uavs=3)
    small = _interrupted(tmp_path, "small", "ppo", PPO, monkeypatch, uavs=2)
    shutil.copy(big / "checkpoint.pt", small / "checkpoint.pt")
    code, err = _resume(tmp_path, "small", "ppo", capsys)
    _refused(code, err, "checkpoint.pt", "num_uavs = 3")
    assert not (tmp_path / "small").exists()


def test_an_edited_config_toml_is_refused(tmp_path, monkeypatch, capsys):
    work = _interrupted(tmp_path, "run", "ppo", PPO, monkeypatch)
    cfg = work / "config.toml"
    cfg.write_text(cfg.read_text().replace("num_sensors = 4", "num_sensors = 5"))
    code, err = _resume(tmp_path, "run", "ppo", capsys)
    _refused(code, err, "num_sensors")


def test_the_run_resumes_when_nothing_was_changed(tmp_path, monkeypatch, capsys):
    _interrupted(tmp_path, "run", "ppo", PPO, monkeypatch)
    code, err = _resume(tmp_path, "run", "ppo", capsys)
    assert code == 0, err
    assert (tmp_path / "run" / "policy.pt").is_file()


@pytest.mark.parametrize(("into", "source"), [("ppo", "madqn"), ("madqn", "ppo")])
def test_another_learners_checkpoint_is_refused(tmp_path, monkeypatch, capsys, into, source):
    sets = {"ppo": PPO, "madqn": DQN}
    target = _interrupted(tmp_path, "target", into, sets[into], monkeypatch)
    other = _interrupted(tmp_path, "other", source, sets[source], monkeypatch)
    shutil.copy(other / "checkpoint.pt", target / "checkpoint.pt")
    code, err = _resume(tmp_path, "target", into, capsys)
    _refused(code, err, "checkpoint.pt")


def _rewrite(path: Path, change) -> None:
    state = load_checkpoint(path)
    change(state)
    save_checkpoint(path, state)


def test_wrong_shapes_and_foreign_contents_are_refused(tmp_path, monkeypatch, capsys):
    work = _interrupted(tmp_path, "run", "ppo", PPO, monkeypatch)
    ckpt = work / "checkpoint.pt"
    good = ckpt.read_bytes()

    def bigger(state):
        net = state["trainer"]["net"]
        key = next(k for k, v in net.items() if v.ndim == 2)
        net[key] = torch.zeros(net[key].shape[0] + 1, net[key].shape[1])

    _rewrite(ckpt, bigger)
    code, err = _resume(tmp_path, "run", "ppo", capsys)
    _refused(code, err, "checkpoint.pt", "shape")

    save_checkpoint(ckpt, {"hello": 1})
    code, err = _resume(tmp_path, "run", "ppo", capsys)
    _refused(code, err, "checkpoint.pt")

    ckpt.write_bytes(good)
    _rewrite(ckpt, lambda s: s["trainer"].update(episodes_done={"__numpy_scalar__": "bogus",
                                                                "value": 1}))
    code, err = _resume(tmp_path, "run", "ppo", capsys)
    _refused(code, err, "checkpoint.pt")
