"""The final check of a warm-started run (rl/final_check.py): at the end of training the
trained network and its warm start fly the same episodes of the trainer's own stream and the
warm start is kept only where its paired CI says it is surely better; train-rl records
what it found, and a run interrupted and resumed
ends as the uninterrupted run."""

import json

import torch
from tiny_runs import interrupted_at

from mfg.runs.config import from_mapping
from mfg.runs.intervals import mean_ci95
from mfg.system.scenario import Scenario
from rl.cli import main
from rl.final_check import NOISE, TRAINED, WARM_START, episode_aoi
from rl.mfhppo import PPOTrainer
from rl.train_config import PPOConfig

# Two fast UAVs from a corner depot of a 1200 m field, taught a fixed flight (no search).
FAR = {"num_uavs": 2, "num_sensors": 6, "episode_slots": 12, "area": 1200.0, "v_max": 60.0,
       "uav_start": "depot", "depot_x": 0.05, "depot_y": 0.05, "depot_std": 150.0}
GUIDED = {"hidden": 16, "lstm_hidden": 8, "num_envs": 2, "seq_len": 4, "num_minibatches": 2,
          "epochs": 2, "guide": "warm+kl", "guide_teacher": "flight", "guide_flight_speed": 0.5,
          "guide_bc_episodes": 2, "guide_bc_steps": 4, "guide_final_check": 16}


def trainer(keys=GUIDED, **more) -> PPOTrainer:
    return PPOTrainer(from_mapping(Scenario, {**FAR, "seed": 0}),
                      from_mapping(PPOConfig, {**keys, **more}), 0)


def same_weights(a, b) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_the_warm_start_replaces_the_trained_network_only_where_surely_better():
    # the means compete (the noise is the next test's); a clone that flies like its teacher
    t = trainer(deterministic_eval=True, guide_bc_steps=200, guide_bc_episodes=8)
    for _ in range(3):
        t.iterate()
    trained = {k: v.clone() for k, v in t.net.state_dict().items()}
    warm = t.warm_start
    assert not same_weights(trained, warm)  # PPO moved it
    found = t.finish()
    # the scores are each network's on the check's episodes, flown afresh, and the choice
    # is the paired CI's
    runs = {}
    for name, weights in ((TRAINED, trained), (WARM_START, warm)):
        t.net.load_state_dict(weights)
        runs[name] = episode_aoi(t.policy(), t.scenario, 16, 0)
        assert runs[name].mean() == getattr(found, name)
    diff, half = mean_ci95(runs[WARM_START] - runs[TRAINED])
    assert found.ci95 == half and found.kept == (WARM_START if diff + half < 0 else TRAINED)
    # the clone made to hover (its speed output's bias at -20: v_max sigmoid(-20) ~ 0) is
    # surely worse where the sensors lie far from the depot: the warm start comes back
    speed = max(k for k in warm if k.startswith("actor_c.") and k.endswith(".bias"))
    hovering = {k: v.clone() for k, v in warm.items()}
    hovering[speed][1] = -20.0
    hovering[speed.replace(".bias", ".weight")][1] = 0.0
    t.net.load_state_dict(hovering)
    back = t.finish()
    assert back.kept == WARM_START and back.warm_start < back.trained - back.ci95
    means = lambda w: {k: v for k, v in w.items() if k != NOISE}  # noqa: E731
    assert same_weights(means(t.net.state_dict()), means(warm))
    # and a hovering warm start never displaces the trained network
    t.net.load_state_dict(warm)
    t.warm_start = hovering
    assert t.finish().kept == TRAINED and same_weights(t.net.state_dict(), warm)


def test_no_check_without_a_warm_start_or_when_it_is_off():
    unguided = {k: v for k, v in GUIDED.items() if not k.startswith("guide")}
    assert trainer(unguided, guide="none").finish() is None
    off = trainer(guide_final_check=0)
    off.iterate()
    before = {k: v.clone() for k, v in off.net.state_dict().items()}
    assert off.finish() is None and same_weights(off.net.state_dict(), before)


def _args(out, extra=()):
    sets = [f"{k}={v}" for k, v in FAR.items()] + [f"ppo.{k}={v}" for k, v in GUIDED.items()]
    return ["--algo", "mfhppo", "--out", str(out), "--eval-episodes", "4", "--no-progress",
            "--seed", "0", "--train-episodes", "4",
            *(a for s in sets for a in ("--set", s)), *extra]


def test_train_rl_records_the_check_and_a_resumed_run_ends_alike(tmp_path, monkeypatch):
    import rl.train_run

    whole = tmp_path / "whole"
    assert main(_args(whole)) == 0
    check = json.loads((whole / "final_check.json").read_text())
    assert check["kept"] in (TRAINED, WARM_START) and check["episodes"] == 16
    assert json.loads((whole / "summary.json").read_text())["final_check"] == check

    cut = tmp_path / "cut"
    monkeypatch.setattr(rl.train_run, "train", interrupted_at(2))
    assert main(_args(cut, ["--checkpoint-every", "1"])) == 130
    monkeypatch.undo()
    assert main(["--algo", "mfhppo", "--out", str(cut), "--resume", "--no-progress"]) == 0
    # the warm start is rebuilt alike on resume, so the check finds and keeps the same
    assert json.loads((cut / "final_check.json").read_text()) == check
    load = lambda p: torch.load(p / "policy.pt", weights_only=True)["weights"]  # noqa: E731
    assert same_weights(load(whole), load(cut))


def test_a_sampling_warm_start_flies_with_the_trained_noise():
    """Where the policy samples, the warm start competes with the trained network's action
    noise (annealed by log_std_decay), not its initial one, and is kept with it."""
    t = trainer(log_std_decay=2.0, log_std_decay_episodes=4)
    for _ in range(3):
        t.iterate()
    trained = {k: v.clone() for k, v in t.net.state_dict().items()}
    assert not torch.equal(trained[NOISE], t.warm_start[NOISE])  # annealed since the clone
    found = t.finish()
    quiet_warm = {**t.warm_start, NOISE: trained[NOISE]}
    t.net.load_state_dict(quiet_warm)
    assert episode_aoi(t.policy(), t.scenario, 16, 0).mean() == found.warm_start
    t.net.load_state_dict(trained)
    assert episode_aoi(t.policy(), t.scenario, 16, 0).mean() == found.trained


def test_a_check_of_one_episode_is_refused(tmp_path, capsys):
    """A paired CI needs two episodes: 1 is a one-line refusal (exit 2) and nothing written."""
    out = tmp_path / "one"
    assert main(_args(out, ["--set", "ppo.guide_final_check=1"])) == 2
    err = capsys.readouterr().err
    assert "guide_final_check = 1 is out of range" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and not out.exists()
