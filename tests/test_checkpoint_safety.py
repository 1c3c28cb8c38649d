"""Shared policy and checkpoint files hold tensors and plain data only and load with
weights_only=True: a file with a pickled side effect is refused with exit 2 and the side
effect never happens; the learners' states round-trip exactly (issue 11, row 8)."""

import pathlib

import numpy as np
import pytest
import torch

from mfg.runs.config import UserInputError, dumps_toml
from mfg.system.scenario import Scenario
from rl.checkpoint import load_checkpoint, save_checkpoint
from rl.cli import main as train_main
from rl.dqn_config import DQNConfig
from rl.learned import load_policy
from rl.train_config import PPOConfig

SC = Scenario(num_uavs=2, num_sensors=4, episode_slots=4, area=300.0)


class _SideEffect:
    """Unpickling this creates a file: what a malicious policy.pt could do."""

    def __init__(self, target):
        self.target = target

    def __reduce__(self):
        return (pathlib.Path.touch, (self.target,))


def _evil(path, target):
    torch.save({"algo": "ppo", "scenario": {}, "config": {}, "weights": _SideEffect(target)},
               path)


def test_a_crafted_policy_is_refused_and_runs_nothing(tmp_path):
    target = tmp_path / "PWNED"
    (tmp_path / "run").mkdir()
    _evil(tmp_path / "run" / "policy.pt", target)
    with pytest.raises(UserInputError, match="is refused: it holds more than tensors"):
        load_policy(tmp_path / "run")
    assert not target.exists()


def test_resume_from_a_crafted_checkpoint_exits_2_and_runs_nothing(tmp_path, capsys):
    target = tmp_path / "PWNED"
    work = tmp_path / ".run.training"
    work.mkdir()
    config = {"num_uavs": 2, "num_sensors": 4, "episode_slots": 4,
              "ppo": {"hidden": 8, "lstm_hidden": 4, "num_envs": 2, "num_minibatches": 1}}
    (work / "config.toml").write_text(dumps_toml(config))
    (work / "run.json").write_text('{"algo": "ppo", "episodes": 4, "eval_episodes": 2}')
    _evil(work / "checkpoint.pt", target)
    assert train_main(["--algo", "ppo", "--resume", "--no-progress",
                       "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "checkpoint.pt" in err and "is refused" in err and err.count("\n") == 1, err
    assert not target.exists() and not (tmp_path / "run").exists()


def _same(a, b):
    if isinstance(a, dict):
        assert type(a) is type(b) and a.keys() == b.keys()
        for k in a:
            _same(a[k], b[k])
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _same(x, y)
    elif isinstance(a, torch.Tensor):
        assert torch.equal(a, b)
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    else:
        assert type(a) is type(b) and a == b


def test_plain_data_and_numpy_states_round_trip(tmp_path):
    state = {"pcg": np.random.default_rng(3).bit_generator.state,
             "mt": np.random.MT19937(5).state, "scalar": np.float32(2.5), "n": np.int64(7),
             "buffer": np.arange(12, dtype=np.float32).reshape(3, 4), "flag": True,
             "rows": [{"episode": 2, "avg_aoi": 3.5, "algo": "ppo"}], "pair": (1, None),
             "net": torch.nn.Linear(2, 3).state_dict(), "torch_rng": torch.get_rng_state()}
    save_checkpoint(tmp_path / "c.pt", state)
    _same(state, load_checkpoint(tmp_path / "c.pt"))


def test_something_else_is_refused_when_saved(tmp_path):
    with pytest.raises(TypeError, match="cannot be checkpointed"):
        save_checkpoint(tmp_path / "c.pt", {"trainer": object()})
    assert list(tmp_path.iterdir()) == []


def _drop_timing(row):
    return {k: v for k, v in row.items() if k not in ("agent_steps_per_s", "seconds")}


@pytest.mark.parametrize("algo", ["ppo", "madqn"])
def test_a_learner_resumes_exactly_through_a_weights_only_checkpoint(tmp_path, algo):
    if algo == "madqn":
        from rl.madqn import DQNTrainer
        cfg = DQNConfig(hidden=8, num_envs=2, learning_starts=4, batch_size=4)
        make = lambda: DQNTrainer(SC, cfg, 0, 8)  # noqa: E731
    else:
        from rl.mfhppo import PPOTrainer
        cfg = PPOConfig(hidden=8, lstm_hidden=4, num_envs=2, num_minibatches=1, epochs=1)
        make = lambda: PPOTrainer(SC, cfg, 0)  # noqa: E731
    a = make()
    a.iterate()
    save_checkpoint(tmp_path / "c.pt", {"trainer": a.state_dict()})
    b = make()
    b.load_state_dict(load_checkpoint(tmp_path / "c.pt")["trainer"])
    assert _drop_timing(a.iterate()) == _drop_timing(b.iterate())
