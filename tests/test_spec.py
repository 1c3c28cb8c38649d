"""compare.spec.load_spec, the one reader of experiment files: a grid file and a seeds plan are
told apart by their keys and read into one typed spec; a file of neither form, or a file given
to the command of the other form, is one line naming the keys that decide (exit 2)."""

from __future__ import annotations

from pathlib import Path

import pytest

from compare.cli import main as compare_main
from compare.engine.cli import main as sweep_main
from compare.spec import GRID, SEEDS, load_spec
from mfg.runs.config import UserInputError

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "experiments" / "tiny.toml"
UAVS5 = ROOT / "experiments" / "seeds" / "uavs5.toml"


def test_a_grid_file_reads_as_a_per_seed_spec():
    spec = load_spec(TINY)
    assert (spec.form, spec.name, spec.evaluation, spec.figures) == (GRID, "tiny", "per_seed",
                                                                      ("aoi_vs",))
    assert [m.name for m in spec.methods] == list(spec.experiment.methods) == ["rstd", "greedy"]
    assert dict(spec.grid) == {"num_uavs": (2, 3)} and spec.budgets == () and spec.plan is None


def test_a_seeds_plan_reads_with_its_named_budgets():
    spec = load_spec(UAVS5)
    assert (spec.form, spec.name, spec.evaluation, spec.budgets) == (SEEDS, "uavs5", "common",
                                                                      ("here",))
    assert spec.seeds == (0, 1, 2, 3, 4) and spec.experiment is None
    assert spec.plan.train_episodes == 3000
    here = load_spec(UAVS5, budget="here")
    assert here.plan.train_episodes == 400 and here.title.endswith("reduced budget")


def test_a_grid_file_has_no_named_budget():
    with pytest.raises(UserInputError, match="grid experiment file, which has no named"):
        load_spec(TINY, budget="here")


@pytest.mark.parametrize("command", [
    ["sweep", "{f}", "--out", "{out}"],
    ["compare", "report", "{f}", "--runs", "{out}", "--no-run"],
    ["compare", "seeds", "{f}", "--out", "{out}"],
])
def test_a_file_of_neither_form_is_one_line_naming_the_keys(tmp_path, capsys, command):
    neither = tmp_path / "neither.toml"
    neither.write_text('title = "t"\nseeds = [0, 1]\n')
    out = tmp_path / "out"
    argv = [a.format(f=neither, out=out) for a in command[1:]]
    assert (sweep_main if command[0] == "sweep" else compare_main)(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'figure'" in err and "'methods'" in err
    assert "seeds, title" in err and not out.exists()


def test_each_command_refuses_the_other_form_in_one_line(tmp_path, capsys):
    assert compare_main(["seeds", str(TINY), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "takes a seeds plan" in err and f"mfaoi-sweep {TINY}" in err
    assert compare_main(["report", str(UAVS5), "--runs", str(tmp_path / "r"), "--no-run"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "takes a grid experiment file" in err
    assert not (tmp_path / "o").exists() and not (tmp_path / "r").exists()
