"""``ppo.guide = auto`` (rl/auto_guide.py): on a tiny scenario where motion cannot pay the
learner stays unguided; where it clearly does it picks a flying teacher; train-rl records the
choice in the run's config and its scores in the run's files; --resume keeps it."""

import json
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from tiny_runs import interrupted_at

from mfg.runs.config import from_mapping
from mfg.system.scenario import Scenario
from rl.auto_guide import (
    MFG_TEACHERS,
    SCREEN_RULES,
    TEACHER_RULES,
    mfg_candidates,
    motion_pays,
    rule_name,
    score,
    settle_guide,
    slot_costs,
    smooth_teacher,
)
from rl.cli import main
from rl.mfhppo import PPOTrainer
from rl.train_config import PPOConfig
from rl.train_run import work_dir

# Everything within the link's reach: flying only costs link quality.
NEAR = {"num_uavs": 2, "num_sensors": 4, "episode_slots": 8, "area": 200.0}
# Two fast UAVs from a corner depot of a 1200 m field: most sensors out of reach from it.
FAR = {"num_uavs": 2, "num_sensors": 6, "episode_slots": 12, "area": 1200.0, "v_max": 60.0,
       "uav_start": "depot", "depot_x": 0.05, "depot_y": 0.05, "depot_std": 150.0}
TIMING = ("agent_steps_per_s", "seconds")
SMALL_PPO = {"hidden": 16, "lstm_hidden": 8, "num_envs": 2, "seq_len": 4,
             "num_minibatches": 2, "epochs": 2, "guide_bc_episodes": 2, "guide_bc_steps": 4}


def scenario(settings, seed=0):
    return from_mapping(Scenario, {**settings, "seed": seed})


def test_hovering_where_motion_cannot_pay():
    sc = scenario(NEAR)
    cfg, found = settle_guide(sc, PPOConfig(), 0)
    assert found.choice == "hover" and cfg.guide == "none"
    assert set(found.screen) == {rule_name(r) for r in SCREEN_RULES}
    assert not found.search  # the screen alone decided: no solve, no long search
    # what is left is the default config, with the guide off
    assert cfg == from_mapping(PPOConfig, {"guide": "none"})


def test_a_flying_teacher_where_motion_clearly_pays(tmp_path):
    sc = scenario(FAR)
    screen = score({rule_name(r): r.controller() for r in SCREEN_RULES}, sc, 8, 0, tag=1)
    assert motion_pays(screen) and min(screen.values()) < 0.9 * screen["hover"]
    cfg, found = settle_guide(sc, PPOConfig(), 0, tmp_path / "mfg")
    best = min(found.search, key=found.search.get)
    assert found.choice in (best, "mfg") and found.choice != "hover"
    assert found.search[found.choice] < found.search["hover"]
    assert set(MFG_TEACHERS) <= set(found.search)  # the equilibrium's controllers competed
    assert cfg.guide == "warm+kl" and cfg.log_std_decay == 2.0
    residual = found.choice in MFG_TEACHERS
    assert cfg.guide_teacher == (MFG_TEACHERS[found.choice]["guide_teacher"] if residual
                                 else "flight")
    # an equilibrium teacher is flown as a residual on its motion, a flight rule by 'arrive'
    assert (cfg.heading, cfg.speed) == (("teacher", "teacher") if residual
                                        else ("relative", "arrive"))
    # the residual learns from undiscounted returns (the teacher's flight pays late) and the
    # trained one flies its mean
    assert (cfg.gamma, cfg.gae_lambda, cfg.deterministic_eval) == (
        (1.0, 0.95, True) if residual else (0.9, 0.9, False))
    # the same seed chooses the same; the search never draws the trainer's streams
    again, _ = settle_guide(sc, PPOConfig(), 0, tmp_path / "mfg")
    assert again == cfg


@pytest.mark.parametrize("preset", ["literal", "announce-myopic", "paper-literal"])
def test_a_network_that_takes_no_teacher_trains_unguided(tmp_path, capsys, preset):
    """The presets of the paper's flat network or of the myopic speed cannot take a teacher's
    motion: where motion pays, auto trains them unguided (it searched, then refused them with
    exit 2, and left the training folder behind)."""
    from rl.auto_guide import NO_TEACHER
    from rl.train_config import preset_settings

    cfg = from_mapping(PPOConfig, preset_settings(PPOConfig, preset, {}))
    settled, found = settle_guide(scenario(FAR), cfg, 0, tmp_path / "mfg")
    assert found.choice == NO_TEACHER and not found.search and settled.guide == "none"
    assert not (tmp_path / "mfg").exists()  # nothing solved
    sets = [a for k, v in {**FAR, **SMALL_PPO}.items()
            for a in ("--set", f"{k}={v}" if k in FAR else f"ppo.{k}={v}")]
    out = tmp_path / "run"
    assert main(["--algo", "mfhppo", "--preset", preset, *sets, "--train-episodes", "2",
                 "--eval-episodes", "2", "--no-progress", "--out", str(out)]) == 0
    assert json.loads((out / "teacher_search.json").read_text())["choice"] == NO_TEACHER


def test_a_lookahead_displaces_the_feedback_only_where_it_is_surely_better():
    """Of the equilibrium's controllers the feedback stays the teacher unless a lookahead's
    paired 95% CI against it on the search's episodes lies below 0; a flight rule wins as it
    scores."""
    rng = np.random.default_rng(0)
    feedback = 10.0 + rng.normal(0.0, 0.5, 32)
    noise = rng.normal(0.0, 0.05, 32)
    tie = {"mfg": feedback, "mfg lookahead, h = 0": feedback - 0.01 + noise}
    assert smooth_teacher(tie, "mfg lookahead, h = 0") == "mfg"
    sure = {"mfg": feedback, "mfg lookahead, h = 4": feedback - 0.05 + noise}
    assert smooth_teacher(sure, "mfg lookahead, h = 4") == "mfg lookahead, h = 4"
    flight = {"mfg": feedback, "flight 0.1": feedback - 0.001}
    assert smooth_teacher(flight, "flight 0.1") == "flight 0.1"


def test_the_search_decides_on_the_same_episodes_it_scores(tmp_path):
    """settle_guide's choice is smooth_teacher's on the per-episode costs behind its scores."""
    sc = scenario(FAR)
    _, found = settle_guide(sc, PPOConfig(), 0, tmp_path / "mfg")
    _, equilibrium = mfg_candidates(sc, PPOConfig(), tmp_path / "again")
    rules = {rule_name(r): r.controller() for r in TEACHER_RULES}
    costs = slot_costs({**rules, **equilibrium}, sc, 32, 0, tag=2)
    assert {n: float(c.mean()) for n, c in costs.items()} == found.search
    best = min(found.search, key=found.search.get)
    assert found.choice == smooth_teacher({n: c.mean(axis=0) for n, c in costs.items()}, best)


def test_a_key_the_user_set_keeps_its_value():
    cfg, found = settle_guide(scenario(FAR), PPOConfig(speed_bias=-2.0, log_std_decay=1.0), 0)
    assert found.choice != "hover"
    assert cfg.speed_bias == -2.0 and cfg.log_std_decay == 1.0 and cfg.speed == "arrive"


def test_a_trainer_removes_the_teacher_it_solved(tmp_path, monkeypatch):
    """A trainer built outside train-rl solves its equilibrium in a temporary folder that is
    gone once the guide holds it, and gone too when the solve is interrupted (Ctrl-C)."""
    import tempfile

    import rl.auto_guide

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    trainer = PPOTrainer(scenario(FAR), from_mapping(PPOConfig, SMALL_PPO), 0)
    assert "mfg" in trainer.teacher_search.search and trainer.guide is not None
    trainer.iterate()  # the guide needs no folder
    assert not list(tmp_path.glob("mfaoi_teacher_*"))
    solve = rl.auto_guide.solve_teacher

    def interrupted(sc, folder, *a, **kw):
        solve(sc, folder, *a, **kw)
        raise KeyboardInterrupt

    monkeypatch.setattr(rl.auto_guide, "solve_teacher", interrupted)
    with pytest.raises(KeyboardInterrupt):
        PPOTrainer(scenario(FAR), from_mapping(PPOConfig, SMALL_PPO), 0)
    assert not list(tmp_path.glob("mfaoi_teacher_*"))


def test_an_experiment_cell_reuses_its_recorded_choice(tmp_path, monkeypatch):
    """run_training settles 'auto' for the runs that arrive with it (experiment cells): the
    search's record goes into the run's folder, and a resumed cell takes its choice from it
    with no second search."""
    import rl.train_run
    from rl.methods import learner
    from rl.train_run import LearnerRun, settle_teacher

    work = tmp_path / "cell"
    work.mkdir()
    run = LearnerRun(learner("mfhppo"), "default", scenario(FAR),
                     from_mapping(PPOConfig, SMALL_PPO), 4, 2, out=tmp_path / "out", work=work,
                     resume=False)
    first = settle_teacher(run)
    assert first.cfg.guide == "warm+kl" and (work / "teacher_search.json").is_file()
    assert not (work / "config.toml").exists()  # the cell's learner.toml is its own

    def no_search(*a, **kw):
        raise AssertionError("a resumed cell must not search again")

    monkeypatch.setattr(rl.train_run, "settle_guide", no_search)
    again = settle_teacher(replace(run, resume=True))
    assert again.cfg == first.cfg


def test_the_trainer_settles_auto_itself_and_trains_as_unguided():
    """Where motion does not pay, auto's run is the unguided run, iteration for iteration:
    the search draws none of the trainer's streams."""
    sc = scenario(NEAR)
    trainer = PPOTrainer(sc, from_mapping(PPOConfig, SMALL_PPO), 0)
    assert trainer.cfg.guide == "none" and trainer.guide is None
    assert trainer.teacher_search.choice == "hover"
    unguided = PPOTrainer(sc, from_mapping(PPOConfig, {**{k: v for k, v in SMALL_PPO.items()
                                                  if not k.startswith("guide_")},
                                               "guide": "none"}), 0)
    for _ in range(2):
        a, b = trainer.iterate(), unguided.iterate()
        assert {k: v for k, v in a.items() if k not in TIMING} == \
            {k: v for k, v in b.items() if k not in TIMING}


def _args(out, extra=()):
    sets = [f"{k}={v}" for k, v in FAR.items()] + [f"ppo.{k}={v}" for k, v in SMALL_PPO.items()]
    return ["--algo", "mfhppo", "--out", str(out), "--eval-episodes", "4", "--no-progress",
            "--seed", "0", *(a for s in sets for a in ("--set", s)), *extra]


def test_train_rl_records_the_choice_and_resume_keeps_it(tmp_path, monkeypatch, capsys):
    """The run's config.toml holds what auto chose (never 'auto'), teacher_search.json and
    summary.json the scores; a run interrupted after its search resumes with that choice and
    no second search."""
    import rl.auto_guide
    import rl.train_run

    out = tmp_path / "run"
    monkeypatch.setattr(rl.train_run, "train", interrupted_at(2))
    assert main(_args(out, ["--train-episodes", "4", "--checkpoint-every", "1"])) == 130
    monkeypatch.undo()
    work = work_dir(out)
    recorded = tomllib.loads((work / "config.toml").read_text())["ppo"]
    search = json.loads((work / "teacher_search.json").read_text())
    assert recorded["guide"] == "warm+kl" and search["choice"] != "hover"
    if search["choice"].startswith("mfg"):  # an equilibrium teacher: solved in the run
        assert (work / "teacher_mfg" / "solution.npz").is_file()

    def no_search(*a, **kw):
        raise AssertionError("a resumed run must not search again")

    monkeypatch.setattr(rl.auto_guide, "settle_guide", no_search)
    monkeypatch.setattr(rl.train_run, "settle_guide", no_search)
    assert main(["--algo", "mfhppo", "--out", str(out), "--resume", "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["teacher_search"] == search and summary["training_episodes"] == 4
    assert tomllib.loads((out / "config.toml").read_text())["ppo"] == recorded


def test_a_finished_runs_config_names_its_teacher_where_it_lies(tmp_path):
    """A teacher solved inside the training folder is named, in the finished run's
    config.toml, inside --out (where the folder is renamed to), so --config takes it again;
    a solution elsewhere is left as it is."""
    from mfg.runs.results import write_json
    from rl.methods import learner
    from rl.train_command import record_teacher_at_out
    from rl.train_run import LearnerRun, resolve_configs

    out = tmp_path / "run"
    work = work_dir(out)
    work.mkdir()
    scenario, cfg = resolve_configs("mfhppo", "default", None, ["num_uavs=3", "num_sensors=6"])
    for solution, named in ((work / "teacher_mfg", (out / "teacher_mfg").resolve()),
                            (tmp_path / "elsewhere", (tmp_path / "elsewhere").resolve())):
        run = LearnerRun(learner("mfhppo"), "default", scenario,
                         replace(cfg, guide="warm+kl", guide_teacher="mfg",
                                 guide_solution=str(solution)), 8, 4, out, work, resume=False)
        write_json(work / "run.json", {})
        (work / "config.toml").write_text("", encoding="utf-8")
        record_teacher_at_out(run)
        text = (work / "config.toml").read_text()
        if solution.is_relative_to(work):
            assert Path(tomllib.loads(text)["ppo"]["guide_solution"]) == named
        else:
            assert text == ""  # untouched


@pytest.mark.parametrize("extra, fragment", [
    (["--set", "ppo.guide=sometimes"], "ppo.guide = 'sometimes' is not allowed"),
])
def test_bad_guide_exits_2(tmp_path, capsys, extra, fragment):
    assert main(_args(tmp_path / "bad", extra)) == 2
    assert fragment in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
