"""The quick forms (issue 37): ``certify`` and ``density`` take ``--budget full|quick``, the
report's tiny preset solves on a coarse grid; a budget that does not exist is one line, exit 2,
nothing written; ``--set`` / ``--eval-episodes`` win over a budget; the quick certify runs end
to end (on a small solution) and its page names its budget. Their wall times on the
development machine are benchmarks/quick_forms.py's."""

from __future__ import annotations

import json
import shutil

import pytest

from compare.certify.certificates import CERTIFY_BUDGETS, CertifyConfig, budget_config
from compare.cli import main
from tests.tiny_runs import one_line_error


@pytest.fixture(scope="module")
def solution(tmp_path_factory):
    from mfg.cli import main as solve_main

    out = tmp_path_factory.mktemp("sol") / "mfg"
    assert solve_main(["--set=num_uavs=3", "--set=num_sensors=8", "--set=area=500",
                       "--set=episode_slots=8", "--set=solver.n=8", "--no-figures",
                       "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("command", ["certify", "density"])
def test_an_unknown_budget_is_one_line_exit_2_nothing_written(command, solution, tmp_path,
                                                              capsys):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as stop:
        main([command, "--solution", str(solution), "--budget", "huge", "--out", str(out)])
    assert stop.value.code == 2
    one_line_error(capsys, "--budget", "'huge'", "full", "quick")
    assert list(tmp_path.iterdir()) == []


def test_report_refuses_an_unknown_budget_in_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        main(["report", "--budget", "quick", "--runs", str(tmp_path / "r")])
    assert stop.value.code == 2
    one_line_error(capsys, "--budget", "tiny", "small", "file")


def test_the_quick_certify_budget_is_smaller_and_set_wins_over_it():
    full, quick = CERTIFY_BUDGETS["full"], CERTIFY_BUDGETS["quick"]
    assert full == CertifyConfig()  # full is today's behaviour
    assert len(quick.swarm_sizes()) < len(full.swarm_sizes())
    assert len(quick.layout_list()) == 1 and quick.train_episodes == 0
    assert quick.eval_episodes < full.eval_episodes
    mixed = budget_config("quick", {"sizes": "5,10", "eval_episodes": 4})
    assert mixed.swarm_sizes() == (5, 10) and mixed.eval_episodes == 4
    assert mixed.layouts == quick.layouts  # what --set leaves is the budget's


def test_quick_certify_runs_end_to_end_and_names_its_budget(solution, tmp_path, capsys):
    out = tmp_path / "cert"
    assert main(["certify", "--solution", str(solution), "--budget", "quick",
                 "--set=certify.eval_episodes=4", "--set=certify.select_episodes=2",
                 "--out", str(out), "--no-progress"]) == 0
    cells = json.loads((out / "summary.json").read_text())["cells"]
    assert sorted(c["num_uavs"] for c in cells) == [5, 10, 30]
    assert {c["layout"] for c in cells} == {"uniform"}
    page = (out / "certify.md").read_text(encoding="utf-8")
    assert "--budget quick --set certify.eval_episodes=4" in page
    # a resume continues with the run's own budget (its run.json's): naming one is refused
    shutil.copytree(out, tmp_path / ".again.certify")  # as if stopped after its last cell
    again = ["certify", "--out", str(tmp_path / "again"), "--solution", str(solution),
             "--resume", "--no-progress"]
    capsys.readouterr()
    assert main([*again, "--budget", "quick"]) == 2
    one_line_error(capsys, "--resume", "--budget")
    assert main(again) == 0
    assert "--budget quick --set" in (tmp_path / "again" / "certify.md").read_text("utf-8")


def test_quick_density_runs_fewer_episodes_and_eval_episodes_wins(solution, tmp_path):
    quick, fixed = tmp_path / "quick", tmp_path / "fixed"
    assert main(["density", "--solution", str(solution), "--budget", "quick", "--out",
                 str(quick), "--no-progress"]) == 0
    assert json.loads((quick / "summary.json").read_text())["episodes"] == 50
    assert main(["density", "--solution", str(solution), "--budget", "quick",
                 "--eval-episodes", "6", "--out", str(fixed), "--no-progress"]) == 0
    assert json.loads((fixed / "summary.json").read_text())["episodes"] == 6


@pytest.mark.parametrize(("name", "budget", "n"), [
    ("consistency", "tiny", 16),  # an mfg-only experiment: the coarse grid
    ("consistency", "small", 128),  # the small and file budgets: the file's grid
    ("consistency", "file", 128),
    ("nash_vs_cooperative", "tiny", 16),  # the solver's default grid (32), coarsened
    ("fig5_trajectories", "tiny", None),  # learners and heuristics too: solver.* not theirs
])
def test_the_tiny_report_solves_on_a_coarse_grid_only(name, budget, n):
    import argparse
    from pathlib import Path

    from compare.pages.report_cli import REPORT, requested
    from compare.spec import load_spec

    root = Path(__file__).resolve().parents[1]
    exp = load_spec(root / "experiments" / f"{name}.toml").grid_file(REPORT)
    args = argparse.Namespace(budget=budget, train_episodes=None, eval_episodes=None,
                              num_seeds=None, methods=None)
    got = requested(args, exp)
    assert dict(got.settings).get("solver.n") == n
    assert {k: v for k, v in got.settings if k != "solver.n"} == {
        k: v for k, v in exp.settings if k != "solver.n"}  # nothing else changes
    if budget != "tiny":
        assert got.settings == exp.settings
    args.methods = "mfg"  # fig5's mfg cells alone: then the coarse grid applies
    if name == "fig5_trajectories":
        assert dict(requested(args, exp).settings)["solver.n"] == 16


def test_a_file_grid_coarser_than_tiny_is_kept():
    from compare.experiments import Experiment
    from compare.pages.report_cli import PRESETS, coarse_settings

    exp = Experiment("e", "t", "density", ("mfg",), (0,), settings=(("solver.n", 8),))
    assert coarse_settings(exp, exp.methods, PRESETS["tiny"]) == (("solver.n", 8),)
