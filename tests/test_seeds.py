"""``mfaoi-compare seeds``: a tiny multi-seed run end to end (two seeds, a few episodes, I and J
small) writes the IQM table and a marl-eval JSON with the expected structure; it resumes;
one evaluation function gives every method and run the same episodes; bad input is one line."""

from __future__ import annotations

import csv
import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from compare.cli import main
from compare.pages.claims import convergence_episode
from compare.seeds.marl_eval import check_marl_eval
from compare.seeds.plan import load_plan
from mfg.runs.config import UserInputError
from mfg.system.scenario import Scenario
from rl.evaluate import evaluate
from rl.methods import METHODS, VARIANTS, Kind, make_heuristic

TINY = """
title = "tiny multi-seed check"
methods = ["rstd", "greedy", "matching", "greedy-hover", "mfhppo"]
seeds = [0, 1]
eval_seed = 0
[set]
num_uavs = 3
num_sensors = 6
episode_slots = 8
[budget]
train_episodes = 16
eval_episodes = 6
[budget.per_method_seeds]
greedy-hover = 1
"""


def read_csv(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(path.read_text(encoding="utf-8").splitlines()))


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("seeds")
    plan = root / "tiny.toml"
    plan.write_text(TINY, encoding="utf-8")
    out = root / "out"
    assert main(["seeds", str(plan), "--out", str(out)]) == 0
    return plan, out


def test_tiny_run_writes_the_iqm_table(tiny_run):
    _, out = tiny_run
    rows = read_csv(out / "iqm.csv")
    assert [r["method"] for r in rows] == ["rstd", "greedy", "matching", "greedy-hover", "mfhppo"]
    for r in rows:
        assert int(r["runs"]) == (1 if r["method"] == "greedy-hover" else 2)
        lo, q, hi = float(r["iqm_low"]), float(r["iqm"]), float(r["iqm_high"])
        assert 0 < lo <= q <= hi
        per_seed = [float(v) for v in r["per_seed_means"].split()]
        assert len(per_seed) == int(r["runs"]) and min(per_seed) - 1e-3 <= q <= max(per_seed) + 1e-3
    by = {r["method"]: r for r in rows}
    assert int(by["mfhppo"]["train_episodes"]) == 16 and int(by["greedy"]["train_episodes"]) == 0
    # greedy is deterministic: no spread between runs
    assert float(by["greedy"]["iqm_low"]) == float(by["greedy"]["iqm_high"])
    # each IQM also as a ratio to the relaxation floor of the same episodes, which bounds it
    from rl.bound import evaluation_bounds
    from rl.floor import relaxation_floor

    floor = relaxation_floor(Scenario(num_uavs=3, num_sensors=6, episode_slots=8), 6, 0).mean
    bound = evaluation_bounds(Scenario(num_uavs=3, num_sensors=6, episode_slots=8), 6,
                              0).bound.mean()
    for r in rows:
        assert float(r["iqm_over_floor"]) == pytest.approx(float(r["iqm"]) / floor, rel=1e-4)
        assert float(r["iqm_over_floor"]) >= 1.0
        # and to the lower bound on every policy (rl.bound), never below the floor
        assert float(r["iqm_over_bound"]) == pytest.approx(float(r["iqm"]) / bound, rel=1e-4)
        assert float(r["iqm_over_bound"]) <= float(r["iqm_over_floor"])
        # and to the strongest hand rule, the max-weight assignment, where the plan runs it
        assert float(r["iqm_over_matching"]) == pytest.approx(
            float(r["iqm"]) / float(by["matching"]["iqm"]), rel=1e-4)
    assert float(by["matching"]["iqm_over_matching"]) == 1.0
    report = (out / "report.md").read_text(encoding="utf-8")
    assert "| MF-HPPO (default) (`mfhppo`) | 2 | 16 |" in report
    assert "IQM / `matching` |" in report and "| IQM / bound |" in report
    paired = read_csv(out / "paired.csv")
    assert ("mfhppo", "matching") in {(r["method"], r["minus"]) for r in paired}
    # the paper's claims are made at J = 100 or 400: not testable at J = 6; ours hold anywhere
    claim = next(line for line in report.splitlines()
                 if line.startswith("| MF-HPPO below greedy max-weight"))
    cells = [c.strip() for c in claim.split("|")]
    assert cells[2] == "I = 3, J = 6" and cells[5] == "2 / 2" and cells[6] == "16 / 0"
    assert cells[7] in ("lower AoI (significant)", "higher AoI (significant)",
                        "level (CI holds 0)")
    assert "| MF-HPPO below MADQN (abstract: up to) | J = 100 | 45% | not run |" in report
    assert (out / "training_curves.png").stat().st_size > 0
    curves = read_csv(out / "curves.csv")
    assert {r["method"] for r in curves} == {"mfhppo"}
    assert {int(r["episode"]) for r in curves} == {8, 16}  # 8 episodes per iteration


def test_tiny_run_writes_marl_eval_json(tiny_run):
    _, out = tiny_run
    doc = json.loads((out / "marl_eval.json").read_text(encoding="utf-8"))
    check_marl_eval(doc)
    (task, algos), = doc["mfaoi"].items()
    assert task == "uav_aoi_episode_slots=8_num_sensors=6_num_uavs=3"
    assert list(algos) == ["rstd", "greedy", "matching", "mfhppo"]  # greedy-hover: one seed
    run = algos["mfhppo"]["seed_1"]
    assert set(run) == {"step_0", "absolute_metrics"}
    assert run["step_0"]["step_count"] == 16 * 8  # training episodes x slots
    assert algos["greedy"]["seed_0"]["step_0"]["step_count"] == 0
    assert len(run["step_0"]["avg_aoi"]) == 6
    assert run["step_0"]["neg_avg_aoi"] == [-a for a in run["step_0"]["avg_aoi"]]
    seeds = read_csv(out / "seeds.csv")
    row = next(r for r in seeds if r["method"] == "mfhppo" and r["seed"] == "1")
    assert float(row["avg_aoi_mean"]) == pytest.approx(np.mean(run["step_0"]["avg_aoi"]),
                                                       rel=1e-5)
    bad = json.loads(json.dumps(doc))
    del bad["mfaoi"][task]["rstd"]["seed_1"]
    with pytest.raises(ValueError, match="differ"):
        check_marl_eval(bad)


def test_rerun_resumes_without_retraining_and_publishes(tiny_run, tmp_path, capsys):
    plan, out = tiny_run
    result = out / "cells" / "mfhppo__episodes=16__seed=0" / "result.json"
    before = result.stat().st_mtime_ns
    docs = tmp_path / "docs"
    assert main(["seeds", str(plan), "--out", str(out), "--docs", str(docs)]) == 0
    assert result.stat().st_mtime_ns == before
    printed = capsys.readouterr().out
    assert "seed 0:" not in printed  # no run was redone
    # a short summary and where the page is, not the page's tables (issue 24)
    assert "(`greedy`): IQM " in printed and "|" not in printed
    assert f"The whole report (paired differences, claims, curves): {out / 'report.md'}" in printed
    page = (docs / "seeds_tiny.md").read_text(encoding="utf-8")
    assert "](seeds_tiny_curves.png)" in page and (docs / "seeds_tiny_curves.png").is_file()
    assert "Made by `mfaoi-compare seeds" in page and "Budget (training episodes" in page
    check_marl_eval(json.loads((docs / "seeds_tiny_marl_eval.json").read_text("utf-8")))
    assert not (docs / "cells").exists()
    # the runs' records beside the page: claims and figures read them as the folder itself
    records = docs / "records" / "seeds_tiny"
    assert sorted(p.name for p in records.iterdir()) == [".mfaoi-results", "cells", "plan.toml"]
    cells = sorted(p.name for p in (out / "cells").iterdir() if (p / "result.json").is_file())
    assert sorted(p.name for p in (records / "cells").iterdir()) == cells
    assert not list(records.rglob("*.pt")) and not list(records.rglob("*.npz"))
    for folder, where in ((out, "a"), (records, "b")):
        assert main(["claims", str(folder), "--docs", str(tmp_path / where)]) == 0
    rows = [(tmp_path / w / "claims.csv").read_text("utf-8").splitlines() for w in "ab"]
    assert [r.split(",")[:-1] for r in rows[0]] == [r.split(",")[:-1] for r in rows[1]]
    # every run records the commit of the code that made it, and the page says which
    from mfg.runs.files import source_revision
    commit = json.loads((records / "cells" / cells[0] / "versions.json").read_text("utf-8"))[
        "mfaoi_commit"]
    assert commit == source_revision() and commit != ""
    assert f"Code: commit {commit} (all {len(cells)} runs)." in page
    # publishing again replaces the copy it wrote (a rerun of the same command)
    (records / "cells" / cells[0] / "result.json").unlink()
    assert main(["seeds", str(plan), "--out", str(out), "--docs", str(docs)]) == 0
    assert (records / "cells" / cells[0] / "result.json").is_file()


def test_claims_command_reads_seeds_folders(tiny_run, tmp_path, capsys):
    _, tiny_seeds_folder = tiny_run
    docs = tmp_path / "docs"
    assert main(["claims", str(tiny_seeds_folder), "--docs", str(docs)]) == 0
    page = (docs / "claims.md").read_text(encoding="utf-8")
    assert "# The paper's claims, tested over seeds" in page
    assert "| MF-HPPO below greedy max-weight (`mfhppo` vs `greedy`) | I = 3, J = 6 |" in page
    assert f"`{tiny_seeds_folder}`: tiny multi-seed check" in page
    table_lines = [line for line in page.splitlines() if line.startswith("| ")]
    assert len((docs / "claims.csv").read_text(encoding="utf-8").splitlines()) == len(table_lines)


def test_claims_command_refuses_a_folder_it_did_not_write(tmp_path, capsys):
    docs = tmp_path / "docs"
    assert main(["claims", str(tmp_path), "--docs", str(docs)]) == 2
    err = capsys.readouterr().err
    assert "not a folder of mfaoi-compare seeds" in err and err.count("\n") == 1
    assert not docs.exists()


@pytest.mark.parametrize("edit", [
    lambda r: r.pop("train_seconds"),
    lambda r: r.update(avg_aoi_mean=None),
    lambda r: r.update(curve=[[8, "x"]]),
])
def test_claims_refuses_a_malformed_result(tiny_run, tmp_path, capsys, edit):
    _, out = tiny_run
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    result = copy / "cells" / "mfhppo__episodes=16__seed=0" / "result.json"
    data = json.loads(result.read_text(encoding="utf-8"))
    edit(data)
    result.write_text(json.dumps(data), encoding="utf-8")
    docs = tmp_path / "docs"
    assert main(["claims", str(copy), "--docs", str(docs)]) == 2
    err = capsys.readouterr().err
    assert ("is malformed" in err or "lacks train_seconds" in err) and err.count("\n") == 1
    assert not docs.exists()


def test_every_run_sees_the_same_episodes():
    """A plan's cells are scored by rl.evaluate.evaluate on the episodes of the evaluation seed
    with the run's seed as the policy's own stream (compare.seeds.cells)."""
    sc = Scenario(num_uavs=3, num_sensors=6, episode_slots=8, seed=0)
    greedy = make_heuristic("greedy")
    # run seed == eval seed: the default evaluation
    ours = evaluate(greedy, sc, 5, 0, policy_seed=0, batch_size=2).avg_aoi
    np.testing.assert_array_equal(ours, evaluate(greedy, sc, 5, 0, batch_size=2).avg_aoi)
    # a deterministic policy scores the same whatever the run's own seed: same episodes
    np.testing.assert_array_equal(ours, evaluate(greedy, sc, 5, 0, policy_seed=7,
                                                 batch_size=2).avg_aoi)
    # a random one differs only through its own stream
    rstd = make_heuristic("rstd")
    assert not np.array_equal(evaluate(rstd, sc, 5, 0, policy_seed=0).avg_aoi,
                              evaluate(rstd, sc, 5, 0, policy_seed=1).avg_aoi)


def test_per_seed_evaluation_scores_run_k_on_seed_k(tmp_path):
    """``evaluation = "per_seed"``: run k of every method is scored on the episodes of seed k
    (as a sweep's cells are), recorded as such and refused by a plan of the other protocol."""
    from compare.seeds.cells import checked_result
    from compare.seeds.table import read_table

    p = tmp_path / "per_seed.toml"
    p.write_text('title = "x"\nmethods = ["greedy"]\nseeds = [0, 1]\nevaluation = "per_seed"\n'
                 '[set]\nnum_uavs = 3\nnum_sensors = 6\nepisode_slots = 8\n'
                 '[budget]\neval_episodes = 3\n', encoding="utf-8")
    out = tmp_path / "out"
    assert main(["seeds", str(p), "--out", str(out)]) == 0
    plan = load_plan(out / "plan.toml")
    assert plan.evaluation == "per_seed" and plan.eval_seeds == (0, 1)
    for k in (0, 1):
        r = read_table(out).results["greedy"][k]
        assert r["eval_seed"] == k and r["evaluation"] == "per_seed"
        want = evaluate(make_heuristic("greedy"), plan.scenario(k), 3, k, policy_seed=k).avg_aoi
        assert r["avg_aoi"] == want.tolist()
    assert read_table(out).results["greedy"][0] != read_table(out).results["greedy"][1]
    common = dataclasses.replace(plan, evaluation="common")
    with pytest.raises(UserInputError, match="evaluated per_seed, the plan says common"):
        checked_result(out / "cells" / "greedy__episodes=0__seed=1" / "result.json", common,
                       "greedy", 1)


def test_mfaoi_sweep_runs_a_seeds_plan_as_seeds_does(tmp_path, capsys):
    """One runner command for both file kinds: ``mfaoi-sweep PLAN.toml`` is ``mfaoi-compare
    seeds PLAN.toml`` (same tables); an option of the other file kind is one line, exit 2."""
    from compare.engine.cli import main as sweep_main

    p = tmp_path / "plan.toml"
    p.write_text('title = "x"\nmethods = ["greedy", "rstd"]\nseeds = [0, 1]\n[set]\n'
                 'num_uavs = 2\nnum_sensors = 4\nepisode_slots = 4\n[budget]\n'
                 'eval_episodes = 2\n', encoding="utf-8")
    assert sweep_main([str(p), "--out", str(tmp_path / "a")]) == 0
    assert main(["seeds", str(p), "--out", str(tmp_path / "b")]) == 0
    for name in ("iqm.csv", "paired.csv", "marl_eval.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    capsys.readouterr()
    assert sweep_main([str(p), "--out", str(tmp_path / "c"), "--dry-run"]) == 2
    assert "--dry-run is an option of grid experiment files" in capsys.readouterr().err
    tiny = Path(__file__).resolve().parents[1] / "experiments" / "tiny.toml"
    assert sweep_main([str(tiny), "--out", str(tmp_path / "d"), "--budget", "here"]) == 2
    assert "--budget is an option of seeds plans" in capsys.readouterr().err
    assert not (tmp_path / "c").exists() and not (tmp_path / "d").exists()


def test_a_grid_plan_runs_one_seeds_folder_per_point(tmp_path, capsys):
    """``[grid]`` in a plan: one spec for a figure's scenarios (Fig. 3a's five I values were
    five files). Each point runs into ``DIR/NAME__KEY=V/`` with the tables a one-point plan
    gives (byte for byte), and the figures and claims read the grid's folder as a whole."""
    head = 'title = "g"\nmethods = ["greedy", "rstd"]\nseeds = [0, 1]\n'
    rest = '[budget]\neval_episodes = 2\n'
    grid = tmp_path / "g.toml"
    grid.write_text(head + 'figures = ["fig3a"]\n[set]\nnum_sensors = 4\nepisode_slots = 4\n'
                    '[grid]\nnum_uavs = [2, 3]\n' + rest, encoding="utf-8")
    assert [p.name for p in load_plan(grid).points()] == ["g__num_uavs=2", "g__num_uavs=3"]
    out = tmp_path / "grid"
    assert main(["seeds", str(grid), "--out", str(out)]) == 0
    drawn = (out / "seeds_fig3a_uavs.csv").read_text(encoding="utf-8")  # the plan's figure
    assert drawn.startswith("method,x,") and not (out / "seeds_fig4_training.md").exists()
    one = tmp_path / "g__num_uavs=3.toml"
    one.write_text(head.replace('"g"', '"g (num_uavs = 3)"') + '[set]\nnum_sensors = 4\n'
                   'episode_slots = 4\nnum_uavs = 3\n' + rest, encoding="utf-8")
    assert main(["seeds", str(one), "--out", str(tmp_path / "one")]) == 0
    for name in ("iqm.csv", "paired.csv", "marl_eval.json", "plan.toml"):
        assert (out / "g__num_uavs=3" / name).read_bytes() == (
            tmp_path / "one" / name).read_bytes(), name
    capsys.readouterr()
    assert main(["figures", str(out)]) == 0
    page = capsys.readouterr().out
    assert "| method | I = 2 | I = 3 |" in page and f"`{out / 'g__num_uavs=2'}`" in page
    assert main(["seeds", str(grid), "--out", str(out)]) == 0  # resumes: nothing to redo
    grid.write_text(grid.read_text().replace("[2, 3]", "[2, 4]"), encoding="utf-8")
    assert main(["seeds", str(grid), "--out", str(out)]) == 2  # another grid: refused


def test_convergence_episode():
    curve = [[8 * (k + 1), 10.0 if k < 30 else 5.0] for k in range(60)]
    # the 10-iteration moving average is within 5% of 5.0 from the 10th iteration after the
    # drop, whose episode is 8 * (30 + 10)
    assert convergence_episode(curve) == 8 * 40
    assert np.isnan(convergence_episode(curve[:5]))


@pytest.mark.parametrize(("text", "message"), [
    ('title = "x"\nmethods = ["nope"]\nseeds = [0, 1]\n', "methods"),
    ('title = "x"\nmethods = ["greedy"]\nseeds = [0]\n', "seeds"),
    ('title = "x"\nmethods = ["greedy"]\nseeds = [0, 1]\n[budget]\neval_episodes = 1\n',
     "budget.eval_episodes = 1 is out of range"),
    ('title = "x"\nmethods = ["greedy"]\nseeds = [0, 1]\n[set]\nnum_uavs = 0\n', "num_uavs"),
    ('title = "x"\nmethods = ["greedy"]\nseeds = [0, 1]\nwhat = 1\n', "unknown key 'what'"),
    ('title = "x"\nmethods = [["greedy"]]\nseeds = [0, 1]\n', "methods"),
    ('title = "x"\nmethods = ["greedy"]\nseeds = [[0], [1]]\n', "seeds"),
    ('title = "x"\nmethods = ["greedy"]\nseeds = [0, 1]\nbudget = 5\n', "budget must be a table"),
    ('title = "x"\nmethods = ["greedy"]\nseeds = [0, 1]\n[budget]\nper_method = 3\n',
     "budget.per_method must be a table"),
    ('title = "x"\nmethods = ["mfhppo"]\nseeds = [0, 1]\n[set]\n"ppo.clip" = 0.0\n', "clip"),
    ('title = "x"\nmethods = ["mfhppo"]\nseeds = [0, 1]\n[set]\n"ppo.nope" = 1\n', "nope"),
    ('title = "x"\nmethods = ["mfg"]\nseeds = [0, 1]\n[set]\n"solver.polling" = "x"\n',
     "polling"),
    ('title = "x"\nmethods = ["mfg"]\nseeds = [0, 1]\n[set]\n"solver.nope" = 1\n', "nope"),
    ('title = "x"\nmethods = ["greedy"]\nseeds = [0, 1]\nevaluation = "own"\n',
     "evaluation = 'own' is not allowed: expected one of 'common', 'per_seed'"),
    ('title = "x"\nmethods = ["greedy"]\nseeds = [0, 1]\nfigures = ["fig9"]\n',
     "figures = \\['fig9'\\]: expected some of fig3a, fig3b, fig4"),
    ('title = "x"\nmethods = ["greedy"]\nseeds = [0, 1]\n[grid]\nnum_uavs = []\n',
     "grid.num_uavs = \\[\\]: expected a non-empty list"),
    ('title = "x"\nmethods = ["greedy"]\nseeds = [0, 1]\n[grid]\nnum_uavs = [2, 0]\n',
     "num_uavs"),
    ('title = "x"\nmethods = ["greedy"]\nseeds = [0, 1]\n[set]\nnum_uavs = 2\n[grid]\n'
     'num_uavs = [3]\n', "grid.num_uavs is also in \\[set\\]"),
])
def test_bad_plans_are_one_line(tmp_path, text, message):
    p = tmp_path / "bad.toml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(UserInputError, match=message):
        load_plan(p)


def test_bad_command_line_exits_2_and_writes_nothing(tmp_path, capsys):
    plan = tmp_path / "tiny.toml"
    plan.write_text(TINY, encoding="utf-8")
    out = tmp_path / "out"
    assert main(["seeds", str(plan), "--out", str(out), "--eval-episodes", "1"]) == 2
    assert main(["seeds", str(plan), "--out", str(out), "--methods", "madqn"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(e.startswith("mfaoi-compare: error: ") for e in err)
    assert not out.exists()


def test_learner_settings_reach_their_own_learner_only(tmp_path):
    """Fig. 6's plan sets ``ppo.clip``: the PPO learners train with it, MADQN and the task do
    not see it, and the dotted and the table spelling are one setting."""
    from compare.seeds.plan import Plan, learner_section

    base = 'title = "x"\nmethods = ["mfhppo", "mfhppo-nolstm", "madqn", "greedy"]\nseeds = [0, 1]\n'
    p = tmp_path / "clip.toml"
    p.write_text(base + '[set]\nnum_uavs = 3\n"ppo.clip" = 0.3\n', encoding="utf-8")
    q = tmp_path / "table.toml"
    q.write_text(base + '[set]\nnum_uavs = 3\n[set.ppo]\nclip = 0.3\n', encoding="utf-8")
    plan = load_plan(p)
    assert plan.settings == load_plan(q).settings == (("num_uavs", 3), ("ppo.clip", 0.3))
    assert plan.scenario_settings() == {"num_uavs": 3}
    assert plan.scenario(0).num_uavs == 3
    ppo = plan.learner_settings(VARIANTS["mfhppo-nolstm"], 4)
    assert ppo == {"num_uavs": 3, "ppo.clip": 0.3, "seed": 4}
    assert plan.learner_settings(VARIANTS["madqn"], 4) == {"num_uavs": 3, "seed": 4}
    assert learner_section(VARIANTS["madqn"]) == "madqn"
    assert isinstance(plan, Plan)


def test_solver_settings_reach_the_mfg_solve_and_key_it(tmp_path, monkeypatch):
    """A plan's ``solver.*`` keys (``solver.polling = "matching"``: the matching mean-field
    model) are the MFG controller's: its solve-mfg gets them, its shared solve is keyed by them
    and its record carries them; the task and the other methods do not see them."""
    from compare.seeds import cells as seed_cells
    from compare.seeds.plan import check_learner_keys_used

    p = tmp_path / "matching.toml"
    p.write_text('title = "x"\nmethods = ["mfg", "greedy"]\nseeds = [0, 1]\n[set]\n'
                 'num_uavs = 3\n"solver.polling" = "matching"\n', encoding="utf-8")
    plan = load_plan(p)
    assert plan.scenario_settings() == {"num_uavs": 3}
    assert plan.solver_settings() == {"solver.polling": "matching"}
    assert seed_cells.solution_folder(tmp_path, plan, 0).name == "mfg_solution__polling=matching"
    defaults = dataclasses.replace(plan, settings=(("num_uavs", 3),))
    assert seed_cells.solution_folder(tmp_path, defaults, 0).name == "mfg_solution"
    per_seed = dataclasses.replace(defaults, evaluation="per_seed")
    assert seed_cells.solution_folder(tmp_path, per_seed, 1).name == "mfg_solution__seed=1"
    assert seed_cells.provenance(plan, "mfg", 0)["solver"] == {"solver.polling": "matching"}
    assert "solver" not in seed_cells.provenance(plan, "greedy", 0)
    with pytest.raises(UserInputError, match="read by the MFG controller only"):
        check_learner_keys_used(plan.scaled(None, None, None, ["greedy"]), str(p))
    seen = []

    def refuse(folder, scenario, solver, mode="nash"):  # the test is what it is asked to solve
        seen.append((folder, scenario, solver, mode))
        raise UserInputError("stopped by the test")

    monkeypatch.setattr(seed_cells.equilibrium, "solve_into", refuse)
    with pytest.raises(UserInputError, match="stopped by the test"):
        seed_cells.run_cell(plan, "mfg", 0, tmp_path / "out", log=lambda _: None)
    folder, scenario, solver, mode = seen[0]
    assert solver.polling == "matching" and scenario.num_uavs == 3 and mode == "nash"
    assert folder == tmp_path / "out" / "mfg_solution__polling=matching"


def test_every_registered_method_has_a_label_and_a_kind():
    assert {m.kind for m in VARIANTS.values()} == set(Kind)
    assert all(m.label for m in VARIANTS.values())
    # what trains is what has a training budget: our learners and BenchMARL's
    assert {m.kind for m in VARIANTS.values() if m.trains} == {Kind.LEARNER, Kind.BENCHMARL}
    # one name space: every registered method is also a variant at its defaults
    assert all(VARIANTS[name].algo == name and VARIANTS[name].preset == "default"
               and not VARIANTS[name].discrete for name in METHODS)


def test_a_named_budget_replaces_the_budget_its_methods_and_title(tmp_path, capsys):
    """``[budgets.NAME]`` in the plan file instead of a twin file: its keys replace
    ``[budget]``'s, ``methods`` runs some of the plan's; a budget the file lacks, a method not
    of the plan and an unknown key are one line each, exit 2, before anything runs."""
    base = ('title = "full"\nmethods = ["greedy", "mfhppo", "madqn"]\nseeds = [0, 1]\n'
            "[budget]\ntrain_episodes = 3000\neval_episodes = 10\n")
    p = tmp_path / "plan.toml"
    p.write_text(base + '[budgets.here]\ntitle = "small"\nmethods = ["greedy", "mfhppo"]\n'
                 "train_episodes = 5\n[budgets.here.per_method]\nmfhppo = 7\n",
                 encoding="utf-8")
    full, here = load_plan(p), load_plan(p, "here")
    assert (full.title, full.train_episodes, full.methods) == ("full", 3000,
                                                               ("greedy", "mfhppo", "madqn"))
    assert (here.title, here.methods, here.eval_episodes) == ("small", ("greedy", "mfhppo"), 10)
    assert here.episodes_for("mfhppo") == 7 and here.episodes_for("greedy") == 0
    out = str(tmp_path / "out")
    for text, budget, words in (
            (base, "here", ("--budget 'here'", "none")),
            (base + "[budgets.here]\nmethods = [\"rstd\"]\n", "here", ("budgets.here.methods",)),
            (base + "[budgets.x]\nepisodes = 3\n", None, ("budgets.x.episodes",))):
        p.write_text(text, encoding="utf-8")
        capsys.readouterr()
        argv = ["seeds", str(p), "--out", out] + (["--budget", budget] if budget else [])
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and all(w in err for w in words), err
    assert not Path(out).exists()

